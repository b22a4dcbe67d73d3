"""The HDF5 log reader (``.h5``, ``.hdf5``, ``.hdf``): named numeric datasets, at the top level or in
groups, read in blocks with h5py.

Each 1-D (or n x 1 / 1 x n) real dataset is a signal named by its path (``rig/sensors/y``), matched by
its last component (:mod:`~piezo_uio.logs.signals`); its unit is the dataset's ``unit`` or ``units``
attribute when it has one. The time is a dataset ``t`` or ``time``. Datasets of other shapes and types
are not signals (a 2-D table is not read by position). Every block is sliced from the datasets when it is
needed: memory stays at a few blocks.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Sequence

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.logs.blocks import ArraySource, shorten
from piezo_uio.logs.schema import REQUIRED
from piezo_uio.logs.signals import Signal, signal_source

__all__ = ["open_hdf5", "h5_signals", "h5_source", "H5Vector"]

_MAX_OBJECTS = 100_000  # objects visited in a file (a hostile file with millions of groups stays bounded)
_PIECE_ROWS = 1 << 16  # samples of a chunked dataset read at a time (rounded up to whole chunks)
_MAX_PIECE_BYTES = 64 << 20  # a chunk larger than this (as float64) is sliced as asked instead


def _text(value: Any) -> str | None:
    if value is None:
        return None
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if hasattr(value, "shape") and getattr(value, "size", 0) == 1:
        return _text(value.reshape(-1)[0])
    return str(value)


def h5_signals(h5: Any, path: str) -> list[Signal]:
    """The signals of an open h5py file: every real numeric vector dataset, by its path."""
    import h5py

    out: list[Signal] = []
    count = 0

    def visit(name: str, obj: Any) -> None:
        nonlocal count
        count += 1
        if count > _MAX_OBJECTS:
            raise LogError(f"{path}: more than {_MAX_OBJECTS} objects in the HDF5 file")
        if not isinstance(obj, h5py.Dataset) or name.split("/")[-1].startswith("#"):
            return
        shape = obj.shape
        if shape is None or len(shape) == 0 or len(shape) > 2 or (len(shape) == 2 and min(shape) != 1):
            return
        if obj.dtype.kind not in "biuf":
            return
        attrs = obj.attrs
        unit = _text(attrs.get("unit", attrs.get("units", attrs.get("Unit"))))
        out.append(Signal(name, H5Vector(obj), unit))

    h5.visititems(visit)
    return out


def h5_source(path: str, what: str, build: Callable[[Any], ArraySource]) -> ArraySource:
    """``build(h5)`` on the HDF5 file ``path`` opened with h5py (closed again unless the source keeps it);
    whatever a corrupt or hostile file makes h5py raise is one LogError naming the file (``what``: the
    kind of file, for the message)."""
    import h5py

    try:
        h5 = h5py.File(path, "r")
    except Exception as exc:
        raise LogError(f"{path}: not a readable {what} file ({shorten(str(exc), 80)})") from None
    try:
        return build(h5)
    except LogError:
        h5.close()
        raise
    except Exception as exc:  # whatever a corrupt HDF5 file makes h5py raise: one line naming the file
        h5.close()
        raise LogError(f"{path}: not a readable {what} log ({type(exc).__name__}: {shorten(str(exc), 80)})") from None
    except BaseException:
        h5.close()
        raise


def open_hdf5(path: str, mapping: Mapping[str, str], block_rows: int,
              required: Sequence[str] = REQUIRED) -> ArraySource:
    """The source of an HDF5 log (blocks of ``block_rows`` samples)."""
    return h5_source(path, "HDF5", lambda h5: signal_source(path, "hdf5", h5_signals(h5, path), mapping, block_rows,
                                                            required, closer=h5.close))


class H5Vector:
    """A row or column HDF5 dataset (or row ``row`` of a 2-D one: a MATLAB matrix's column, dimensions
    reversed) seen as a 1-D vector, sliced lazily and in order.

    A chunked dataset is read a whole number of its chunks at a time (about :data:`_PIECE_ROWS` samples,
    at most :data:`_MAX_PIECE_BYTES`), the last piece kept for the next slices: HDF5 decompresses a chunk
    that does not fit its chunk cache on every read that touches it, so a file written with chunks much
    longer than a block would be decompressed once per block (quadratic time) if it were sliced block by
    block. Chunks beyond the byte bound are sliced as asked (bounded memory, slower)."""

    def __init__(self, ds: Any, row: int | None = None):
        self.ds = ds
        self.row = row
        if row is not None:
            self.axis = 1
        else:
            self.axis = 0 if ds.ndim == 1 or ds.shape[0] != 1 else 1
        self.shape = (int(ds.shape[self.axis]) if ds.ndim else 1,)
        chunks = ds.chunks if ds.ndim else None
        along = int(chunks[self.axis]) if chunks else 0
        across = int(np.prod(chunks, dtype=np.int64)) // along if along else 0
        self._piece = 0
        if along and across * along * 8 <= _MAX_PIECE_BYTES:
            self._piece = along * max(1, _PIECE_ROWS // along)
        self._buf: np.ndarray | None = None
        self._buf_start = -1

    def _read(self, start: int, stop: int) -> np.ndarray:
        sl = slice(start, stop)
        if self.ds.ndim == 0:
            return np.asarray(self.ds[()], dtype=np.float64).reshape(1)[sl]
        if self.ds.ndim == 1:
            return np.asarray(self.ds[sl], dtype=np.float64)
        if self.row is not None:
            return np.asarray(self.ds[self.row, sl], dtype=np.float64)
        sel = (sl, 0) if self.axis == 0 else (0, sl)
        return np.asarray(self.ds[sel], dtype=np.float64)

    def __getitem__(self, sl: slice) -> np.ndarray:
        start, stop, _ = sl.indices(self.shape[0])
        piece = self._piece
        if not piece or stop <= start:
            return self._read(start, stop)
        parts = []
        pos = start
        while pos < stop:
            first = pos - pos % piece
            if self._buf_start != first:
                self._buf = None  # (the old piece is let go before the next is read)
                self._buf = self._read(first, min(self.shape[0], first + piece))
                self._buf_start = first
            assert self._buf is not None
            take = self._buf[pos - first: stop - first]
            parts.append(take)
            pos += take.shape[0]
        return parts[0] if len(parts) == 1 else np.concatenate(parts)
