"""Tables written in the format the output's extension names, atomically (nothing half-written is left).

==============  ==========================================================================================
extension       what is written
==============  ==========================================================================================
``.csv`` etc.   CSV under one header row (:func:`~piezo_uio.logs.writers.write_csv_atomic`)
``.npy``        a 2-D float64 array, the columns in the header's order (streaming)
``.mat``        one double column vector per column, named as the CSV columns (MATLAB ``load``): MAT v5
                while every variable is under :data:`MAT5_VARIABLE_BYTES`, else MAT v7.3 (HDF5)
``.parquet``    one float64 column per column, written row group by row group (pyarrow)
==============  ==========================================================================================

``.mat`` outputs are staged: the rows go to a temporary .npy next to the target first (streamed, any
length), then each column is written from its memory map, one at a time (one column in memory); the
temporary file is removed
whatever happens. ``extra`` adds variables to a .mat file (``excitation``'s From Workspace matrix).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from typing import Any, Iterable, Iterator, Sequence

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.logs.writers import NPY_HEADER_BYTES, AtomicWriter, write_csv_atomic, write_npy_header

__all__ = ["TABLE_EXTENSIONS", "MAT5_VARIABLE_BYTES", "table_format", "write_table", "convert_npy"]

#: extension -> format of a table output
TABLE_EXTENSIONS: Mapping[str, str] = {".csv": "csv", ".txt": "csv", ".dat": "csv", ".npy": "npy", ".mat": "mat",
                                       ".parquet": "parquet"}
#: a MAT v5 variable holds at most 2**31 bytes; a column larger than this is written as MAT v7.3
MAT5_VARIABLE_BYTES = (1 << 31) - (1 << 16)
_MAT73_HEADER = b"MATLAB 7.3 MAT-file, Platform: piezo_uio, Created by: piezo_uio HDF5 schema 1.00 ."


def table_format(path: str | os.PathLike[str]) -> str:
    """The format of table output ``path`` by its extension ("csv" for another one: the caller checks
    the extension first, :func:`piezo_uio.files.outputs.output_format`)."""
    return TABLE_EXTENSIONS.get(os.path.splitext(os.fspath(path))[1].lower(), "csv")


def _blocks(chunks: Iterable[np.ndarray], k: int) -> Iterable[np.ndarray]:
    for block in chunks:
        block = np.asarray(block, dtype=np.float64)
        block = block.reshape(block.shape[0], -1)
        if block.shape[1] != k:
            raise ValueError(f"block has {block.shape[1]} columns, header {k}")
        yield block


def _write_npy_stream(f: Any, chunks: Iterable[np.ndarray], k: int) -> int:
    n = 0
    f.write(b"\0" * NPY_HEADER_BYTES)
    for block in _blocks(chunks, k):
        f.write(np.ascontiguousarray(block, dtype="<f8").tobytes())
        n += block.shape[0]
    write_npy_header(f, n, k)
    return n


def _write_parquet(path: str, header: Sequence[str], chunks: Iterable[np.ndarray], comments: Sequence[str]) -> int:
    import pyarrow as pa
    import pyarrow.parquet as pq

    meta = {b"piezo_uio": "\n".join(comments).encode("utf-8")} if comments else None
    schema = pa.schema([pa.field(h, pa.float64()) for h in header], metadata=meta)
    n = 0
    with AtomicWriter(path, "wb") as f:
        with pq.ParquetWriter(f, schema) as w:
            for block in _blocks(chunks, len(header)):
                w.write_table(pa.table({h: block[:, j] for j, h in enumerate(header)}, schema=schema),
                              row_group_size=1 << 20)
                n += block.shape[0]
    return n


def convert_npy(src: str, path: str, header: Sequence[str], extra: Mapping[str, np.ndarray] | None = None) -> int:
    """Write the (n, k) float64 .npy ``src`` as the .mat or .parquet table ``path`` (columns named by
    ``header``), atomically; returns n."""
    arr = np.load(src, mmap_mode="r")
    if table_format(path) == "parquet":
        return _write_parquet(path, header, (arr[s:s + (1 << 20)] for s in range(0, arr.shape[0], 1 << 20)), ())
    n = int(arr.shape[0])
    big = n * 8 > MAT5_VARIABLE_BYTES or any(np.asarray(v).nbytes > MAT5_VARIABLE_BYTES for v in (extra or {}).values())
    with AtomicWriter(path, "wb") as f:
        if not big:
            import scipy.io

            scipy.io.savemat(f, _Columns(arr, header, extra or {}), do_compression=False, oned_as="column")
        else:
            _write_mat73(f, arr, header, extra or {})
    return n


class _Columns(Mapping):
    """The variables of a .mat file: column j of ``arr`` as ``header[j]`` (an n x 1 array made when it
    is written, so that one column at a time is in memory), then ``extra``."""

    def __init__(self, arr: np.ndarray, header: Sequence[str], extra: Mapping[str, np.ndarray]):
        self.arr, self.index, self.extra = arr, {h: j for j, h in enumerate(header)}, extra

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self.index:
            return np.ascontiguousarray(self.arr[:, self.index[name]])[:, None]
        return np.asarray(self.extra[name])

    def __iter__(self) -> Iterator[str]:
        yield from self.index
        yield from (k for k in self.extra if k not in self.index)

    def __len__(self) -> int:
        return len(self.index) + sum(1 for k in self.extra if k not in self.index)


def _write_mat73(f: Any, arr: np.ndarray, header: Sequence[str], extra: Mapping[str, np.ndarray]) -> None:
    """MAT v7.3: an HDF5 file after a 512-byte user block holding MATLAB's text header; an n x 1 column
    is the (1, n) dataset MATLAB writes, with its MATLAB_class attribute."""
    import h5py

    with h5py.File(f, "w", userblock_size=512) as h5:
        step = 1 << 20
        for j, name in enumerate(header):
            ds = h5.create_dataset(name, shape=(1, arr.shape[0]), dtype="<f8", chunks=(1, min(step, max(1, arr.shape[0]))))
            for s in range(0, arr.shape[0], step):
                ds[0, s:s + step] = arr[s:s + step, j]
            ds.attrs["MATLAB_class"] = np.bytes_("double")
        for name, value in extra.items():
            ds = h5.create_dataset(name, data=np.asarray(value, dtype="<f8").T)
            ds.attrs["MATLAB_class"] = np.bytes_("double")
    f.seek(0)
    f.write(_MAT73_HEADER.ljust(116) + b"\0" * 8 + b"\x00\x02IM")


def write_table(path: str | os.PathLike[str], header: Sequence[str], chunks: Iterable[np.ndarray],
                digits: int | None = None, comments: Sequence[str] = (),
                extra: Mapping[str, np.ndarray] | None = None) -> int:
    """Write (n, k) float blocks under ``header`` in the format of ``path``'s extension (see the module),
    atomically; returns the number of rows. ``digits`` and ``comments`` as for
    :func:`~piezo_uio.logs.writers.write_csv_atomic` (CSV; comments go into a Parquet file's metadata,
    nowhere in .npy and .mat); ``extra``: more .mat variables."""
    path = os.fspath(path)
    fmt = table_format(path)
    if fmt == "csv":
        return write_csv_atomic(path, header, chunks, digits=digits, comments=comments)
    if fmt == "npy":
        with AtomicWriter(path, "wb") as f:
            return _write_npy_stream(f, chunks, len(header))
    if fmt == "parquet":
        return _write_parquet(path, header, chunks, comments)
    target = os.path.realpath(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(target) + ".", suffix=".npy",
                                   dir=os.path.dirname(target))
    except OSError as exc:
        raise LogError(f"{path}: cannot write: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            _write_npy_stream(f, chunks, len(header))
        return convert_npy(tmp, path, header, extra)
    finally:
        os.unlink(tmp)
