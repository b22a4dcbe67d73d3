"""Blocks of samples as the format readers produce them, and what the readers share.

:class:`RawBlock` is a block of samples before the reader's checks (a :class:`LogChunk` after them);
:class:`ArraySource` streams column vectors (.mat, structured .npy) block by block; :class:`BufferPool`
reuses the big block buffers. A source (:class:`LogSource`: one per format) yields RawBlocks from
``blocks()`` and raises :class:`PendingError` when it finds an error after rows that are still to be
checked (the first error in file order wins).
:func:`os_error` and :func:`shorten` give the readers' and writers' messages their one form.
"""

from __future__ import annotations

import functools
import math
import sys
from dataclasses import dataclass
from typing import Any, Iterator, Protocol

import numpy as np

from piezo_uio.errors import LogError

__all__ = ["quiet_fp", "RawBlock", "block_summary", "interval_range", "empty_block", "column_views",
           "PendingError", "os_error", "shorten", "LogSource", "ArraySource", "BufferPool"]


def quiet_fp(func: Any) -> Any:
    """Run ``func`` with numpy floating-point warnings off (inf - inf, overflowing sums of huge values)."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kw: Any) -> Any:
        with np.errstate(all="ignore"):
            return func(*args, **kw)

    return wrapper

@dataclass
class RawBlock:
    """A block of samples as the sources produce them (F is None when the log has no force column)."""

    t: np.ndarray
    U: np.ndarray
    delta: np.ndarray
    F: np.ndarray | None
    lines: np.ndarray | None
    all_valid: bool | None = None  # U and delta all finite (set by the checks; None: unknown)
    summary: tuple | None = None  # _core.block_summary of the block (see block_summary)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def head(self, k: int) -> "RawBlock":
        return RawBlock(self.t[:k], self.U[:k], self.delta[:k], None if self.F is None else self.F[:k],
                        None if self.lines is None else self.lines[:k])

    def part(self, a: int, b: int) -> "RawBlock":
        return RawBlock(self.t[a:b], self.U[a:b], self.delta[a:b], None if self.F is None else self.F[a:b],
                        None if self.lines is None else self.lines[a:b], True if self.all_valid else None)

    def where(self, i: int, base_row: int) -> str:
        """Where sample ``i`` of the block is in the file: its line (CSV), else its 1-based sample number
        (``base_row``: the samples before the block)."""
        if self.lines is not None:
            return f"line {int(self.lines[i])}"
        return f"sample {base_row + i + 1}"

    @staticmethod
    def of_rows(rows: np.ndarray, force: bool) -> "RawBlock":
        """The block whose t, U, delta (and F when ``force``) are column views of ``rows``, a (n, 5) or
        (n, 7) array with the columns t, Uy, Uz, y, z[, Fy, Fz] (:data:`~piezo_uio.logs.schema.ALL_COLUMNS`)."""
        return RawBlock(rows[:, 0], rows[:, 1:3], rows[:, 3:5], rows[:, 5:7] if force else None, None)

    @staticmethod
    def concat(parts: list["RawBlock"]) -> "RawBlock":
        if len(parts) == 1:
            return parts[0]
        p0 = parts[0]
        return RawBlock(
            np.concatenate([p.t for p in parts]), np.concatenate([p.U for p in parts]),
            np.concatenate([p.delta for p in parts]),
            None if p0.F is None else np.concatenate([p.F for p in parts]),  # type: ignore[misc]
            None if p0.lines is None else np.concatenate([p.lines for p in parts]),  # type: ignore[misc]
        )


def block_summary(raw: RawBlock) -> tuple:
    """``_core.block_summary`` of ``raw``, computed once per block: (min and max interval within the block,
    U finite, delta finite, F finite, min U, max U)."""
    if raw.summary is None:
        from piezo_uio import _core

        raw.summary = _core.block_summary(raw.t, raw.U, raw.delta, raw.F)
    return raw.summary


def interval_range(raw: RawBlock, prev_t: float | None) -> tuple[float, float]:
    """Smallest and largest sample interval of ``raw``, the first one from ``prev_t`` (the previous block's
    last time) when given; NaN for both when an interval is not a number."""
    dmin, dmax = block_summary(raw)[:2]
    if prev_t is not None:
        d0 = float(raw.t[0]) - float(prev_t)
        dmin, dmax = (math.nan, math.nan) if math.isnan(d0) else (min(dmin, d0), max(dmax, d0))
    return dmin, dmax


def empty_block(n: int, force: bool, lines: bool) -> RawBlock:
    """An uninitialised block of ``n`` samples (with F when ``force``, with line numbers when ``lines``)."""
    return RawBlock(np.empty(n), np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2)) if force else None,
                    np.empty(n, dtype=np.int64) if lines else None)


def column_views(raw: RawBlock) -> dict[str, np.ndarray]:
    """Canonical column name -> the 1-D view of ``raw`` it is stored in."""
    out = {"t": raw.t, "Uy": raw.U[:, 0], "Uz": raw.U[:, 1], "y": raw.delta[:, 0], "z": raw.delta[:, 1]}
    if raw.F is not None:
        out["Fy"] = raw.F[:, 0]
        out["Fz"] = raw.F[:, 1]
    return out


class PendingError(Exception):
    """Carries a LogError found by a source after ``raw`` rows that are still to be checked."""

    def __init__(self, error: LogError, raw: RawBlock | None):
        super().__init__(str(error))
        self.error = error
        self.raw = raw


def os_error(path: str, verb: str, exc: OSError) -> LogError:
    """The one-line error of a failed file operation: ``<path>: cannot <verb>: <reason>``."""
    return LogError(f"{path}: cannot {verb}: {exc.strerror or exc}")


def shorten(text: str, n: int = 40) -> str:
    """``text`` cut to ``n`` characters (ending with "...") for an error message."""
    return text if len(text) <= n else text[: n - 3] + "..."


class LogSource(Protocol):
    """What a format's reader is: the file's format name, ``columns`` (canonical name -> name in the file),
    whether it has a force column, ``factors`` and ``units`` (canonical name -> the factor to the canonical
    unit, the unit the file gives; see :mod:`~piezo_uio.logs.units`), its blocks in file order (once) and
    ``close``."""

    format: str
    columns: dict[str, str]
    has_force: bool
    factors: dict[str, float]
    units: dict[str, str]

    def blocks(self) -> Iterator[RawBlock]: ...

    def close(self) -> None: ...


class ArraySource:
    """Column vectors (in memory or memory-mapped / HDF5 datasets) read block by block."""

    def __init__(self, path: str, fmt: str, columns: dict[str, Any], names: dict[str, str],
                 block_rows: int, closer: Any = None, release: Any = None):
        self.path = path
        self.release = release  # release(start, stop): the rows are consumed (memory-mapped pages dropped)
        self.format = fmt
        self.vectors = columns  # canonical -> 1-D array-like
        self.columns = names  # canonical -> name in the file
        self.has_force = "Fy" in names or "Fz" in names
        self.block_rows = max(1, int(block_rows))
        self.closer = closer
        self.factors: dict[str, float] = {}  # canonical -> factor to its unit (logs.units.scale_blocks)
        self.units: dict[str, str] = {}  # canonical -> the unit the file gives
        self.positional = False  # the columns are taken by position (a matrix): the reader checks the order
        lengths = {c: int(v.shape[0]) for c, v in columns.items()}
        if len(set(lengths.values())) > 1:
            shown = ", ".join(f"{names[c]} ({n})" for c, n in lengths.items())
            raise LogError(f"{path}: variables have different lengths: {shown}")
        self.n = next(iter(lengths.values()))
        if self.n == 0:
            raise LogError(f"{path}: no samples (the variables are empty)")

    def blocks(self) -> Iterator[RawBlock]:
        try:
            for start in range(0, self.n, self.block_rows):
                stop = min(self.n, start + self.block_rows)
                raw = empty_block(stop - start, self.has_force, False)
                for canon, target in column_views(raw).items():
                    vec = self.vectors.get(canon)
                    target[:] = np.nan if vec is None else vec[start:stop]
                if self.release is not None:
                    self.release(start, stop)
                yield raw
        except LogError:
            raise
        except Exception as exc:  # a truncated or corrupt HDF5 / memory-mapped file
            raise LogError(f"{self.path}: cannot read: {shorten(str(exc) or type(exc).__name__, 80)}") from None
        finally:
            self.close()

    def close(self) -> None:
        if self.closer is not None:
            try:
                self.closer()
            except Exception:  # pragma: no cover - closing a file that is already gone
                pass
            self.closer = None


class BufferPool:
    """Reusable numpy buffers for a stream of blocks: :meth:`get` returns a free buffer of at least the
    asked rows (its first rows are then the caller's), allocating one only when none is free. A buffer is
    free when nothing else refers to it (no view of it is alive anywhere: numpy views keep their base), so
    a block handed on (a queue, a writer thread, a caller holding a chunk) is never overwritten. Reuse
    matters because the pages of a fresh block of tens of MB cost about as much to fault in as the
    observer takes to fill them."""

    def __init__(self, cols: int, dtype: Any = np.float64, keep: int = 6):
        self.cols = int(cols)
        self.dtype = np.dtype(dtype)
        self.keep = int(keep)
        self._bufs: list[np.ndarray] = []

    def get(self, rows: int, min_rows: int = 0) -> np.ndarray:
        """A C-contiguous (>= rows, cols) buffer (2-D; 1-D of >= rows when cols == 0); a new one has
        max(rows, min_rows) rows."""
        rows = int(rows)
        for i in range(len(self._bufs)):  # (not enumerate: its tuple would hold one more reference)
            b = self._bufs[i]
            # references: the list, b, getrefcount's argument
            if sys.getrefcount(b) <= 3:
                if b.shape[0] >= rows:
                    return b
                del self._bufs[i]  # free but too small: dropped (blocks grow only at the start)
                break
        shape = (max(rows, int(min_rows)),) if self.cols == 0 else (max(rows, int(min_rows)), self.cols)
        b = np.empty(shape, self.dtype)
        if len(self._bufs) < self.keep:
            self._bufs.append(b)
        return b
