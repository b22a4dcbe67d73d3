"""The binary .npy log reader (the fast format).

A 2-D float64 array of shape (n, 5) or (n, 7) whose columns are :data:`~piezo_uio.logs.schema.NPY_COLUMNS`
(``t, Uy, Uz, y, z[, Fy, Fz]``) in that order, C order; or a 1-D structured array whose field names are
the column names (then the column mapping applies). A plain native float64 array is read block by block
into reused buffers; any other is read through ``np.load(mmap_mode="r")``, its pages dropped as they are
consumed, so only the block being processed is in memory. Written by
:func:`piezo_uio.logs.writers.write_npy` (streaming), or by ``np.save(path, np.column_stack([t, Uy, Uz,
y, z]))``; NaN marks invalid samples as in CSV.
"""

from __future__ import annotations

import mmap
from typing import IO, Iterator, Mapping, Sequence

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.logs.blocks import ArraySource, BufferPool, RawBlock, os_error, shorten
from piezo_uio.logs.columns import resolve_columns
from piezo_uio.logs.schema import NPY_COLUMNS, REQUIRED
from piezo_uio.logs.signals import matrix_signals, signal_source

__all__ = ["open_npy"]


def _mmap_releaser(arr: np.ndarray):
    """release(start, stop) dropping the pages of rows [start, stop) of a row-major np.memmap from this
    process (they stay in the page cache): streaming a long .npy log then keeps the resident memory at
    about one block instead of the whole file. None where that is not possible."""
    mm = getattr(arr, "_mmap", None)
    if mm is None or not hasattr(mm, "madvise") or not hasattr(mmap, "MADV_DONTNEED") or \
            not arr.flags.c_contiguous or arr.ndim < 1:
        return None
    base = int(getattr(arr, "offset", 0)) % mmap.ALLOCATIONGRANULARITY  # the data's offset in the mapping
    row = int(arr.strides[0])
    page = mmap.PAGESIZE

    def release(start: int, stop: int) -> None:
        lo = base + start * row
        hi = base + stop * row
        lo -= lo % page
        hi -= hi % page  # keep the partly used last page
        if hi > lo:
            try:
                mm.madvise(mmap.MADV_DONTNEED, lo, hi - lo)
            except (OSError, ValueError):  # pragma: no cover - advice only
                pass

    return release


def open_npy(path: str, mapping: Mapping[str, str], block_rows: int,
             required: Sequence[str] = REQUIRED) -> ArraySource | _NpyBlocks:
    """The source of a .npy log (blocks of ``block_rows`` samples); LogError on a file that is not one."""
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except Exception as exc:  # a corrupt header raises assorted types (ValueError, TokenError, ...)
        raise LogError(f"{path}: not a readable .npy file ({shorten(str(exc) or type(exc).__name__, 80)})") from None
    if not isinstance(arr, np.ndarray):
        raise LogError(f"{path}: not a .npy array file")
    if arr.dtype.names:
        if arr.ndim != 1:
            raise LogError(f"{path}: a structured .npy log must be 1-D (shape {arr.shape})")
        names = list(arr.dtype.names)
        idx = resolve_columns(names, mapping, path, required)
        vecs = {}
        for c, i in idx.items():
            if arr.dtype[names[i]].kind not in "biuf" or arr.dtype[names[i]].shape:
                raise LogError(f"{path}: field {names[i]!r} is not a real number")
            vecs[c] = arr[names[i]]
        return ArraySource(path, "npy", vecs, {c: names[i] for c, i in idx.items()}, block_rows,
                            release=_mmap_releaser(arr))
    if arr.ndim != 2 or arr.shape[1] not in (5, 7) or arr.dtype.kind not in "biuf":
        raise LogError(
            f"{path}: a .npy log must be a real (n, 5) or (n, 7) array with columns "
            f"{', '.join(NPY_COLUMNS)} (got shape {arr.shape}, type {arr.dtype})"
        )
    if mapping:  # the columns named data:1 .. data:k (as a .mat matrix's), mapped by --columns
        src = signal_source(path, "npy", matrix_signals("data", arr), mapping, block_rows, required)
        src.release = _mmap_releaser(arr)
        return src
    if arr.dtype == np.float64 and arr.flags.c_contiguous and isinstance(arr, np.memmap):
        # the common case (what write_npy and estimate write): read blocks with readinto into reused
        # buffers; the columns are views of them (no copies, no page faults of a mapping)
        src = _NpyBlocks(path, int(arr.offset), arr.shape[0], arr.shape[1], block_rows)
        del arr
        return src
    vecs = {c: arr[:, j] for j, c in enumerate(NPY_COLUMNS[: arr.shape[1]])}
    src = ArraySource(path, "npy", vecs, {c: c for c in vecs}, block_rows, release=_mmap_releaser(arr))
    src.positional = True
    return src


class _NpyBlocks:
    """A plain (n, 5) or (n, 7) native float64 .npy log read block by block into reused buffers
    (:class:`BufferPool`); each block's t, U, delta, F are column views of one (rows, k) buffer."""

    format = "npy"

    def __init__(self, path: str, offset: int, n: int, k: int, block_rows: int):
        self.path = path
        self.n, self.k = int(n), int(k)
        if self.n == 0:
            raise LogError(f"{path}: no samples (the array is empty)")
        self.block_rows = max(1, int(block_rows))
        self.columns = {c: c for c in NPY_COLUMNS[:k]}
        self.has_force = k == 7
        self.factors: dict[str, float] = {}
        self.units: dict[str, str] = {}
        self.positional = True
        self.pool = BufferPool(k)
        try:
            self.f: IO[bytes] | None = open(path, "rb", buffering=0)
            self.f.seek(offset)
        except OSError as exc:
            raise os_error(path, "open", exc) from None

    def blocks(self) -> Iterator[RawBlock]:
        try:
            for start in range(0, self.n, self.block_rows):
                rows = min(self.n, start + self.block_rows) - start
                buf = self.pool.get(rows, self.block_rows)
                want = rows * self.k * 8
                with memoryview(buf) as mv, mv.cast("B") as b:
                    got = 0
                    while got < want:
                        r = self.f.readinto(b[got:want])  # type: ignore[union-attr]
                        if not r:
                            raise LogError(f"{self.path}: cannot read: the file ends at sample {start + got // (8 * self.k)}"
                                           f" of {self.n} (truncated)")
                        got += r
                yield RawBlock.of_rows(buf[:rows], self.has_force)
        except OSError as exc:
            raise os_error(self.path, "read", exc) from None
        finally:
            self.close()

    def close(self) -> None:
        if self.f is not None:
            self.f.close()
            self.f = None
