"""The MATLAB .mat v7.3 log reader: an HDF5 file read in blocks with h5py.

One numeric vector per column, named as in the CSV header (row or column datasets, all of one length);
each block of samples is sliced from the datasets as it is needed, so memory stays at a few blocks.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

from piezo_uio.errors import LogError
from piezo_uio.logs.blocks import ArraySource
from piezo_uio.logs.columns import resolve_columns
from piezo_uio.logs.hdf5 import H5Vector, h5_signals, h5_source
from piezo_uio.logs.schema import REQUIRED
from piezo_uio.logs.signals import signal_source

__all__ = ["open_mat73"]


def open_mat73(path: str, mapping: Mapping[str, str], block_rows: int,
               required: Sequence[str] = REQUIRED) -> ArraySource:
    """The source of a MATLAB v7.3 log (blocks of ``block_rows`` samples); h5py is imported only when one is opened.

    Top-level vectors named as the columns; else, the vectors inside the file's groups (a struct's
    fields) matched as signals (:mod:`~piezo_uio.logs.signals`)."""
    return h5_source(path, "MATLAB v7.3 (HDF5)", lambda h5: _source(h5, path, mapping, block_rows, required))


def _source(h5: Any, path: str, mapping: Mapping[str, str], block_rows: int, required: Sequence[str]) -> ArraySource:
    import h5py

    try:
        found = [k for k in h5.keys() if isinstance(h5[k], h5py.Dataset) and not k.startswith("#")]
    except Exception as exc:  # a corrupt HDF5 file
        raise LogError(f"{path}: not a readable MATLAB v7.3 (HDF5) file ({type(exc).__name__})") from None
    try:
        idx = resolve_columns(found, mapping, path, required)
    except LogError:
        if not any(isinstance(h5[k], h5py.Group) and not k.startswith("#") for k in h5.keys()):
            raise
        return signal_source(path, "mat-v7.3", h5_signals(h5, path), mapping, block_rows, required,
                             closer=h5.close)
    vecs = {}
    for c, i in idx.items():
        ds = h5[found[i]]
        if ds.shape is None or ds.ndim == 0:  # an empty (null) or 0-d (scalar) dataset
            raise LogError(f"{path}: variable {found[i]!r} is {'empty' if ds.shape is None else 'a scalar'}, "
                           "not a vector")
        if ds.dtype.kind not in "biuf" or ds.attrs.get("MATLAB_class", b"double") in (b"char", b"cell"):
            raise LogError(f"{path}: variable {found[i]!r} is not a real numeric vector (type {ds.dtype})")
        if ds.ndim > 2 or (ds.ndim == 2 and min(ds.shape) != 1):
            raise LogError(f"{path}: variable {found[i]!r} is not a vector (shape {ds.shape[::-1]})")
        vecs[c] = H5Vector(ds)
    return ArraySource(path, "mat-v7.3", vecs, {c: found[i] for c, i in idx.items()}, block_rows, closer=h5.close)
