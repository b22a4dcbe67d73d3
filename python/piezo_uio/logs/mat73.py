"""The MATLAB .mat v7.3 log reader: an HDF5 file read in blocks with h5py.

One numeric vector per column, named as in the CSV header (row or column datasets, all of one length);
each block of samples is sliced from the datasets as it is needed, so memory stays at a few blocks.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.logs.blocks import ArraySource, shorten
from piezo_uio.logs.columns import resolve_columns
from piezo_uio.logs.schema import REQUIRED

__all__ = ["open_mat73", "H5Vector"]


def open_mat73(path: str, mapping: Mapping[str, str], block_rows: int,
               required: Sequence[str] = REQUIRED) -> ArraySource:
    """The source of a MATLAB v7.3 log (blocks of ``block_rows`` samples); h5py is imported only when one is opened."""
    import h5py

    try:
        h5 = h5py.File(path, "r")
    except Exception as exc:
        raise LogError(f"{path}: not a readable MATLAB v7.3 (HDF5) file ({shorten(str(exc), 80)})") from None
    try:
        try:
            found = [k for k in h5.keys() if isinstance(h5[k], h5py.Dataset) and not k.startswith("#")]
        except Exception as exc:  # a corrupt HDF5 file
            raise LogError(f"{path}: not a readable MATLAB v7.3 (HDF5) file ({type(exc).__name__})") from None
        idx = resolve_columns(found, mapping, path, required)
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
        return ArraySource(path, "mat-v7.3", vecs, {c: found[i] for c, i in idx.items()}, block_rows,
                            closer=h5.close)
    except LogError:
        h5.close()
        raise
    except Exception as exc:  # whatever else a hostile HDF5 file makes h5py raise: one line naming the file
        h5.close()
        raise LogError(f"{path}: not a readable MATLAB v7.3 (HDF5) log ({type(exc).__name__}: "
                       f"{shorten(str(exc), 80)})") from None
    except BaseException:
        h5.close()
        raise


class H5Vector:
    """A row or column HDF5 dataset seen as a 1-D vector (sliced lazily)."""

    def __init__(self, ds: Any):
        self.ds = ds
        self.axis = 0 if ds.ndim == 1 or ds.shape[0] != 1 else 1
        self.shape = (int(ds.shape[self.axis]) if ds.ndim else 1,)

    def __getitem__(self, sl: slice) -> np.ndarray:
        if self.ds.ndim == 0:
            return np.asarray(self.ds[()], dtype=np.float64).reshape(1)[sl]
        if self.ds.ndim == 1:
            return np.asarray(self.ds[sl], dtype=np.float64)
        sel = (sl, 0) if self.axis == 0 else (0, sl)
        return np.asarray(self.ds[sel], dtype=np.float64)
