"""The MATLAB .mat v7.3 log reader: an HDF5 file read in blocks with h5py.

One numeric vector per column, named as in the CSV header (row or column datasets, all of one length);
else a ControlDesk recording or a Simulink "Structure With Time" variable, mapped to signals as for MAT v5
(:mod:`~piezo_uio.logs.mat_structs`); else the vectors inside the file's groups (a struct's fields).

MATLAB's v7.3 layout: a variable is a dataset (dimensions reversed; ``MATLAB_class`` attribute; ``char``
as uint16 codes; ``MATLAB_empty`` for an empty array) or, for a struct, a group of its fields; a struct
*array* is a group whose fields are datasets of object references (one per element, into ``#refs#``),
and a cell array a dataset of references with ``MATLAB_class`` ``cell``. Text and short arrays (a
ControlDesk ``XIndex``) are read at once; the long numeric arrays stay in the file and each block of
samples is sliced from them as it is needed, so memory stays at a few blocks.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.logs.blocks import ArraySource
from piezo_uio.logs.columns import resolve_columns
from piezo_uio.logs.hdf5 import H5Vector, h5_signals, h5_source
from piezo_uio.logs.mat_structs import STRUCT_FIELDS, struct_signals
from piezo_uio.logs.schema import REQUIRED
from piezo_uio.logs.signals import signal_source

__all__ = ["open_mat73", "mat73_value"]

_SMALL = 64  # elements of a numeric array read at once (XIndex, dimensions); longer ones stay lazy
_MAX_TEXT = 1 << 16  # characters of a char array (a name, a unit, a description)
_MAX_ELEMENTS = 100_000  # elements of a struct or cell array (a hostile file stays bounded)
_MAX_DEPTH = 8  # nesting of structs and cells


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
        groups = [k for k in h5.keys() if isinstance(h5[k], h5py.Group) and not k.startswith("#")]
        if not groups:
            raise
        structs = {k: mat73_value(h5, h5[k], f"{path}: {k}", fields=STRUCT_FIELDS) for k in groups
                   if _recording(h5[k])}
        signals, times = struct_signals(structs, path)
        if signals:
            return signal_source(path, "mat-v7.3", signals, mapping, block_rows, required, times=times,
                                 closer=h5.close)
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


def _recording(group: Any) -> bool:
    """Whether a top-level struct looks like a ControlDesk recording or a Simulink Structure With Time."""
    keys = set(group.keys())
    return {"X", "Y"} <= keys or {"time", "signals"} <= keys


def _class(obj: Any) -> str | None:
    cls = obj.attrs.get("MATLAB_class")
    if isinstance(cls, bytes):
        return cls.decode("ascii", errors="replace")
    return None if cls is None else str(cls)


class H5Array:
    """A numeric MATLAB array left in a v7.3 file: ``shape`` and ``dtype`` in MATLAB's order; ``vector()``
    (a vector's samples) and ``column(j)`` (the j-th column of an n x m matrix) are sliced block by block."""

    def __init__(self, ds: Any):
        self.ds = ds
        self.shape = tuple(int(d) for d in ds.shape[::-1])
        self.dtype = ds.dtype

    def vector(self) -> H5Vector:
        return H5Vector(self.ds)

    def column(self, j: int) -> H5Vector:
        return H5Vector(self.ds, row=j)


def _deref(h5: Any, refs: Any, where: str, depth: int, fields: Any) -> list[Any]:
    flat = np.asarray(refs).reshape(-1)  # (dimensions reversed: C order is MATLAB's column order)
    if flat.size > _MAX_ELEMENTS:
        raise LogError(f"{where}: more than {_MAX_ELEMENTS} elements")
    out = []
    for k, ref in enumerate(flat, start=1):
        if not ref:
            raise LogError(f"{where}({k}): a null object reference")
        out.append(mat73_value(h5, h5[ref], f"{where}({k})", depth + 1, fields))
    return out


def mat73_value(h5: Any, obj: Any, where: str, depth: int = 0, fields: Any = None) -> Any:
    """The MATLAB value of the v7.3 object ``obj`` (a group or dataset of the open h5py file ``h5``) in the
    shapes of loadmat's ``simplify_cells``: a struct is a dict, a struct or cell array a list, text a str,
    a short numeric array a numpy array (MATLAB's order), a long one an :class:`H5Array`; None for what a
    log cannot use (objects, function handles). ``where`` names the value in messages; ``fields`` (a set,
    or None: all) the struct fields to read, at every level."""
    import h5py

    if depth > _MAX_DEPTH:
        raise LogError(f"{where}: structs nested more than {_MAX_DEPTH} deep")
    cls = _class(obj)
    if isinstance(obj, h5py.Group):
        if cls not in (None, "struct"):
            return None
        names = [k for k in obj.keys() if not k.startswith("#")]
        if len(names) > _MAX_ELEMENTS:
            raise LogError(f"{where}: more than {_MAX_ELEMENTS} fields")
        members = [obj[k] for k in names]
        array = bool(names) and all(isinstance(m, h5py.Dataset) and h5py.check_ref_dtype(m.dtype) is not None
                                    and _class(m) is None for m in members)  # one reference per element
        kept = [i for i, k in enumerate(names) if fields is None or k in fields]
        names, members = [names[i] for i in kept], [members[i] for i in kept]
        if array and names:
            values = {k: _deref(h5, m[()], f"{where}.{k}", depth, fields) for k, m in zip(names, members)}
            sizes = {len(v) for v in values.values()}
            if len(sizes) != 1:
                raise LogError(f"{where}: the fields of a struct array have different sizes")
            return [{k: v[i] for k, v in values.items()} for i in range(sizes.pop())]
        return {k: mat73_value(h5, m, f"{where}.{k}", depth + 1, fields) for k, m in zip(names, members)}
    if obj.attrs.get("MATLAB_empty", 0):
        return "" if cls == "char" else np.zeros((0,))
    if obj.shape is None:
        return None
    if h5py.check_ref_dtype(obj.dtype) is not None:
        return _deref(h5, obj[()], where, depth, fields) if cls == "cell" else None
    if cls == "char":
        if obj.size > _MAX_TEXT:
            raise LogError(f"{where}: a char array of more than {_MAX_TEXT} characters")
        codes = np.asarray(obj[()]).T.reshape(-1)
        return "".join(chr(int(c)) for c in codes)
    if obj.dtype.kind in "biuf" and obj.size <= _SMALL:
        return np.asarray(obj[()]).T
    return H5Array(obj)
