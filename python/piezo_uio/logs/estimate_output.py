"""The ``estimate`` command's output: ``t, Fy_hat, Fz_hat, y_hat, z_hat, x1..xn, valid``, written chunk by
chunk and atomically by :class:`EstimateWriter`.

As CSV (values rounded to 9 significant digits, t to 12: the text of
:func:`~piezo_uio.logs.writers.format_csv_block`, which the compiled formatter ``_core.format_estimate_csv``
/ ``format_estimate_rows`` writes for 1..12 digits) or, for a ``.npy`` path, in the binary format
(:meth:`EstimateWriter.write_rows` writes the rows of ``Estimator.run_rows`` as they are); a ``.mat``
or ``.parquet`` path is written as a temporary .npy next to it, converted at the end
(:func:`~piezo_uio.logs.table_writer.convert_npy`) and removed. The bytes reach
the disk through :mod:`~piezo_uio.logs.direct_io` (a file), or are written in order (standard output, a
device, a FIFO).
"""

from __future__ import annotations

import os
import sys
from typing import IO, Any, Sequence

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.logs import direct_io
from piezo_uio.logs.blocks import os_error
from piezo_uio.logs.table_writer import convert_npy, table_format
from piezo_uio.logs.writers import NPY_HEADER_BYTES, AtomicWriter, format_csv_block, write_npy_header

__all__ = ["ESTIMATE_COLUMNS", "estimate_header", "EstimateWriter"]

#: Leading columns of the estimate output; then x1..xn and valid.
ESTIMATE_COLUMNS: tuple[str, ...] = ("t", "Fy_hat", "Fz_hat", "y_hat", "z_hat")


def estimate_header(n_states: int) -> list[str]:
    """Column names of the estimate output: t, Fy_hat, Fz_hat, y_hat, z_hat, x1..xn, valid."""
    return list(ESTIMATE_COLUMNS) + [f"x{i}" for i in range(1, int(n_states) + 1)] + ["valid"]


class EstimateWriter:
    """Writes the estimate output chunk by chunk, atomically (nothing is left at ``path`` on failure).

    Usage::

        with EstimateWriter(out_path, n_states=12) as w:
            for chunk in reader.iter_chunks():
                ...
                w.write(chunk.t, F_hat, delta_hat, x_hat, chunk.valid)

    t (n,); F_hat (n, 2) mN; delta_hat (n, 2) um; x_hat (n, n_states) (None when n_states == 0);
    valid (n,) bool or 0/1. Columns: :func:`estimate_header` (t, Fy_hat, Fz_hat, y_hat, z_hat, x1..xn, valid).
    CSV (default): values rounded to ``digits`` significant digits (t to ``t_digits``), ``comments``
    written first as "# " lines. A path ending in ``.npy`` gives the binary format instead: a 2-D float64
    array with those columns (valid as 0.0 / 1.0), written streaming; comments are not stored.
    """

    def __init__(self, path: str | os.PathLike[str], n_states: int, digits: int = 9, t_digits: int = 12,
                 comments: Sequence[str] = ()):
        self.path = os.fspath(path)
        self.target = self.path  # the output; a .mat or .parquet one is staged as a .npy at self.path
        self.staged = table_format(self.path) in ("mat", "parquet")
        self.n_states = int(n_states)
        self.digits = int(digits)
        self.t_digits = int(t_digits)
        self.comments = list(comments)
        self.columns = estimate_header(self.n_states)
        self.binary = self.staged or self.path.lower().endswith(".npy")
        self.rows = 0
        self._atomic = AtomicWriter(self.path, "wb")
        self._f: IO[bytes] | None = None
        self._text = bytearray()  # the compiled formatter's output buffer (write_rows)

    def __enter__(self) -> "EstimateWriter":
        if self.staged:
            self.path = _staging_path(self.target)
            self._atomic = AtomicWriter(self.path, "wb")
            try:
                return self._enter()
            except BaseException:
                _remove(self.path)
                raise
        return self._enter()

    def _enter(self) -> "EstimateWriter":
        self._f = self._atomic.__enter__()
        try:
            # every byte goes through self._out: direct (uncached) I/O in its own thread where it works,
            # else the page cache with write-behind
            if self._atomic.in_place:
                # standard output, a device or a FIFO: written through in order (no offsets, no page-cache
                # advice); a .npy needs its header rewritten at the end, so only a seekable one takes it
                if self.binary and not _seekable(self._f):
                    raise LogError(f"{self.path}: cannot write a .npy here (its header is written last, the "
                                   "output must be seekable); write CSV to a pipe or standard output")
                self._out = _PlainWriter(self._f, self.path)
            else:
                self._out = (direct_io.DirectWriter(self._f, self.path) if direct_io.supported() else
                             direct_io.WriteBehind(self._f, self.path))
            if self.binary:
                self._out.write(b"\0" * NPY_HEADER_BYTES)
            else:
                head = "".join(f"# {c}\n" for c in self.comments) + ",".join(self.columns) + "\n"
                self._out.write(head.encode("utf-8"))
        except BaseException:
            self._atomic.__exit__(*sys.exc_info())
            raise
        return self

    def write(self, t: np.ndarray, F_hat: np.ndarray, delta_hat: np.ndarray, x_hat: np.ndarray | None,
              valid: np.ndarray, block_rows: int = 262_144) -> None:
        """Append n rows (arrays as in the class documentation)."""
        if self._f is None:
            raise RuntimeError("use EstimateWriter as a context manager")
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        n = t.shape[0]
        F_hat = np.asarray(F_hat, dtype=np.float64).reshape(n, 2)
        delta_hat = np.asarray(delta_hat, dtype=np.float64).reshape(n, 2)
        valid_i = np.asarray(valid).reshape(n).astype(np.int64)
        parts = [F_hat, delta_hat]
        if self.n_states:
            parts.append(np.asarray(x_hat, dtype=np.float64).reshape(n, self.n_states))
        if self.binary:
            block = np.empty((n, len(self.columns)))
            block[:, 0] = t
            block[:, 1:-1] = np.concatenate(parts, axis=1)
            block[:, -1] = valid_i
            self._out.write(block.astype("<f8", copy=False))
        elif _fast_csv_ok(self.digits, self.t_digits) and (valid_u := _flags_u8(valid, valid_i)) is not None:
            # the C++ formatter: the same text as format_csv_block, without the concatenation
            from piezo_uio import _core

            for s in range(0, n, block_rows):
                e = min(n, s + block_rows)
                for part in _core.format_estimate_csv(t[s:e], [p[s:e] for p in parts], valid_u[s:e],
                                                      self.t_digits, self.digits, 2):
                    self._out.write(part)
        else:
            rest = np.concatenate(parts, axis=1)
            for s in range(0, n, block_rows):
                e = min(n, s + block_rows)
                self._out.write(format_csv_block([t[s:e], rest[s:e]], [self.t_digits, self.digits], [valid_i[s:e]]))
        self.rows += n

    @property
    def in_place(self) -> bool:
        """Rows can be computed straight into the output's buffers (:meth:`rows_room`, :meth:`commit_rows`):
        the binary format written by the staging writer (Linux) on a little-endian machine."""
        return (self.binary and isinstance(getattr(self, "_out", None), direct_io.DirectWriter)
                and sys.byteorder == "little")

    def rows_room(self, want: int) -> np.ndarray:
        """An (m, 6 + n_states) float64 array, 1 <= m <= ``want``, inside the output's staging buffer (only
        where :attr:`in_place`): fill it with the rows of the binary format (``Estimator.run_rows(out=...)``),
        then :meth:`commit_rows` (m) and let the array go. It saves copying every row into the buffer."""
        if self._f is None:
            raise RuntimeError("use EstimateWriter as a context manager")
        if not self.in_place:
            raise RuntimeError("rows_room: this output is not written in place (see in_place); use write_rows")
        k = len(self.columns)
        mv, m = self._out.reserve(8 * k, want)
        return np.frombuffer(mv, dtype=np.float64, count=m * k).reshape(m, k)

    def commit_rows(self, m: int) -> None:
        """The first ``m`` rows of the last :meth:`rows_room` are filled: append them to the output."""
        self._out.commit(8 * len(self.columns) * int(m))
        self.rows += int(m)

    def write_rows(self, rows: np.ndarray, block_rows: int = 65_536) -> None:
        """Append n rows given as one (n, 6 + n_states) float64 array ``[t, F_hat, delta_hat, x_hat, valid]``
        (valid 1.0 / 0.0), as ``Estimator.run_rows`` returns them: written as they are in the binary format,
        formatted as :meth:`write` does for CSV."""
        if self._f is None:
            raise RuntimeError("use EstimateWriter as a context manager")
        rows = np.asarray(rows, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != len(self.columns):
            raise ValueError(f"rows: expected an array of shape (n, {len(self.columns)}), got {rows.shape}")
        if self.binary:
            self._out.write(np.ascontiguousarray(rows, dtype="<f8"))
            self.rows += rows.shape[0]
            return
        # valid: any value other than 0 is written as 1 by both paths (the compiled formatter and write()),
        # so the column is not checked here (a strided pass over every row, visible in a perf profile of the CSV
        # pipeline)
        if _fast_csv_ok(self.digits, self.t_digits):
            from piezo_uio import _core

            n = rows.shape[0]
            if isinstance(self._out, direct_io.DirectWriter):
                # into the staging buffers directly, one formatting thread (no copy of the text)
                k = rows.shape[1]
                one_row = _core.estimate_rows_capacity(1, k, 1)  # bytes the formatter wants for one row
                row_max = _core.estimate_rows_capacity(2, k, 1) - one_row  # for each further row
                t_digits, digits = self.t_digits, self.digits
                self._out.write_formatted(lambda b, o: _core.format_estimate_rows(b, t_digits, digits, 1, o),
                                          rows, row_max, one_row - row_max)
                self.rows += n
                return
            for s in range(0, n, block_rows):
                block = rows[s:s + block_rows]
                need = _core.estimate_rows_capacity(block.shape[0], block.shape[1], 2)
                if len(self._text) < need:  # one text buffer, reused: no fresh pages to fault in per block
                    self._text = bytearray(need)
                parts = _core.format_estimate_rows(block, self.t_digits, self.digits, 2, self._text)
                with memoryview(self._text) as mv:
                    for off, length in parts:
                        self._out.write(mv[off:off + length])
            self.rows += n
            return
        self.write(rows[:, 0], rows[:, 1:3], rows[:, 3:5], rows[:, 5:-1] if self.n_states else None,
                   rows[:, -1] != 0, block_rows)

    def __exit__(self, *exc: Any) -> None:
        try:
            self._exit(*exc)
            if self.staged and exc[0] is None:
                convert_npy(self.path, self.target, self.columns)
        finally:
            if self.staged:
                _remove(self.path)

    def _exit(self, *exc: Any) -> None:
        if exc[0] is None:
            try:
                self._out.finish()
                if self.binary:
                    try:
                        write_npy_header(self._f, self.rows, len(self.columns))
                    except OSError as e:
                        raise os_error(self.path, "write", e) from None
            except BaseException:
                self._atomic.__exit__(*sys.exc_info())
                raise
        else:
            self._out.abort()
        self._atomic.__exit__(*exc)


def _remove(path: str) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


def _staging_path(target: str) -> str:
    """A new temporary .npy next to ``target`` (its rows before they are written as .mat / .parquet)."""
    import tempfile

    real = os.path.realpath(target)
    try:
        fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(real) + ".", suffix=".npy", dir=os.path.dirname(real))
    except OSError as exc:
        raise os_error(target, "write", exc) from None
    os.close(fd)
    return tmp


def _seekable(f: Any) -> bool:
    try:
        return bool(f.seekable())
    except (OSError, ValueError):
        return False


class _PlainWriter:
    """Writes in order with ``f.write`` (standard output, devices, FIFOs: written through in place)."""

    def __init__(self, f: Any, path: str):
        self.f = f
        self.path = path

    def write(self, data: Any) -> None:
        try:
            self.f.write(data)
        except OSError as exc:
            raise os_error(self.path, "write", exc) from None

    def finish(self) -> None:
        try:
            self.f.flush()
        except OSError as exc:
            raise os_error(self.path, "write", exc) from None

    def abort(self) -> None:
        pass


def _fast_csv_ok(digits: int, t_digits: int) -> bool:
    """The compiled CSV formatter applies (1..12 digits, extension built with it)."""
    if not (1 <= digits <= 12 and 1 <= t_digits <= 12):
        return False
    try:
        from piezo_uio import _core
    except ImportError:  # pragma: no cover - the extension is always built with the package
        return False
    return hasattr(_core, "format_estimate_csv")


def _flags_u8(valid: Any, valid_i: np.ndarray) -> np.ndarray | None:
    """valid as 0/1 uint8 for the compiled formatter, or None when it holds other integers."""
    v = np.asarray(valid).reshape(valid_i.shape[0])
    if v.dtype == bool:
        return v.view(np.uint8)
    if np.all((valid_i == 0) | (valid_i == 1)):
        return valid_i.astype(np.uint8)
    return None
