"""Which reader reads a log: the format from the file's extension, checked against its first bytes.

=========================================  ========================================================
extension                                   reader
=========================================  ========================================================
``.csv .txt .tsv .dat`` (``.gz``), ``-``    CSV (:mod:`~piezo_uio.logs.csv_reader`); a ``.dat`` that
                                            starts as an MDF file is MDF
``.mat``                                    MATLAB v5 (:mod:`~piezo_uio.logs.mat5`: vectors,
                                            ControlDesk / Simulink structs, one matrix) or, when it is
                                            an HDF5 file, v7.3 (:mod:`~piezo_uio.logs.mat73`: the same)
``.npy``                                    the binary format (:mod:`~piezo_uio.logs.npy`)
``.mf4 .mdf``                               ASAM MDF4 or MDF3 (:mod:`~piezo_uio.logs.mdf`, asammdf)
``.tdms``                                   LabVIEW TDMS (:mod:`~piezo_uio.logs.tdms`, npTDMS)
``.h5 .hdf5 .hdf .he5``                     HDF5 named datasets (:mod:`~piezo_uio.logs.hdf5`)
``.parquet .pq``, ``.feather .arrow .ipc``  Parquet, Feather / Arrow IPC (:mod:`~piezo_uio.logs.arrow`)
=========================================  ========================================================

A file whose first bytes are those of another binary format is refused naming both (a renamed file);
another extension is read by its first bytes.
"""

from __future__ import annotations

import os
from typing import Mapping, Sequence

from piezo_uio.errors import LogError
from piezo_uio.logs.blocks import LogSource, os_error
from piezo_uio.logs.csv_reader import CsvSource
from piezo_uio.logs.mat5 import open_mat5
from piezo_uio.logs.mat73 import open_mat73
from piezo_uio.logs.npy import open_npy
from piezo_uio.logs.schema import REQUIRED

__all__ = ["detect_format", "open_source", "FORMAT_EXTENSIONS"]

#: extension -> format ("csv", "mat", "npy", "mdf", "tdms", "hdf5", "parquet", "feather")
FORMAT_EXTENSIONS: Mapping[str, str] = {
    ".csv": "csv", ".txt": "csv", ".dat": "csv", ".tsv": "csv", ".mat": "mat", ".npy": "npy",
    ".mf4": "mdf", ".mdf": "mdf", ".tdms": "tdms", ".h5": "hdf5", ".hdf5": "hdf5", ".hdf": "hdf5",
    ".he5": "hdf5", ".parquet": "parquet", ".pq": "parquet", ".feather": "feather", ".arrow": "feather",
    ".ipc": "feather",
}
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"  # at byte 0, or at 512 after a MATLAB v7.3 file's user block
_CSV_ROW_BYTES = 48  # a CSV row's size as first guessed for the first block (the blocks then measure it)


def _is_hdf5(head: bytes) -> bool:
    """Whether the first bytes ``head`` of a .mat file are those of an HDF5 file (MATLAB v7.3)."""
    return head[512:520] == _HDF5_SIGNATURE or head[:8] == _HDF5_SIGNATURE


def _sniff(head: bytes) -> str | None:
    """The binary format the first bytes ``head`` of a file show, or None."""
    if head.startswith(b"\x93NUMPY"):
        return "npy"
    if head.startswith(b"MATLAB") or head[512:520] == _HDF5_SIGNATURE:
        return "mat"
    if head.startswith(b"MDF     ") or head.startswith(b"UnFinMF "):
        return "mdf"
    if head.startswith(b"TDSm"):
        return "tdms"
    if head.startswith(_HDF5_SIGNATURE):
        return "hdf5"
    if head.startswith(b"PAR1"):
        return "parquet"
    if head.startswith(b"ARROW1"):
        return "feather"
    return None


def _head(path: str) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(4096)
    except OSError as exc:
        raise os_error(path, "open", exc) from None


def detect_format(path: str) -> str:
    """The format of the log at ``path`` (a value of :data:`FORMAT_EXTENSIONS`); LogError when it is none
    of them, or when the file's first bytes show another binary format than its extension says."""
    if path == "-":
        return "csv"  # standard input: CSV text
    low = path.lower()
    if low.endswith(".gz"):
        return "csv"
    ext = os.path.splitext(low)[1]
    fmt = FORMAT_EXTENSIONS.get(ext)
    if fmt == "csv" and ext != ".dat":
        return "csv"
    if fmt is not None and not os.path.isfile(path):
        return fmt  # (a FIFO, a device: read as the extension says)
    head = _head(path)
    sniffed = _sniff(head)
    if fmt == "csv":  # .dat: CSV text, or an MDF file (INCA, CANape)
        return "mdf" if sniffed == "mdf" else "csv"
    if fmt is not None:
        if sniffed is not None and sniffed != fmt and not (fmt == "hdf5" and sniffed == "mat"):
            raise LogError(f"{path}: the extension says {fmt} but the file starts as {sniffed}; rename it")
        return fmt
    if sniffed is not None:
        return sniffed
    known = ", ".join(sorted(FORMAT_EXTENSIONS))
    raise LogError(f"{path}: unknown log format {ext or '(no extension)'!r} (expected {known})")


def _open_mat(path: str, mapping: Mapping[str, str], block_rows: int, required: Sequence[str]) -> LogSource:
    """The source of a .mat log: v7.3 when it is an HDF5 file, else v5."""
    try:
        with open(path, "rb") as f:
            head = f.read(1024)
    except OSError as exc:
        raise os_error(path, "open", exc) from None
    if _is_hdf5(head):
        return open_mat73(path, mapping, block_rows, required)
    return open_mat5(path, mapping, block_rows, required)


def open_source(path: str, mapping: Mapping[str, str], chunk_size: int, block_bytes: int | None = None,
                required: Sequence[str] = REQUIRED) -> LogSource:
    """The source of the log at ``path`` (:class:`~piezo_uio.logs.blocks.LogSource`; except CSV, ``n`` is
    its sample count).

    Blocks hold about ``chunk_size`` samples; ``block_bytes`` (CSV bytes, or samples for the other
    formats) fixes their size instead (tests cut files at every position with it).
    """
    fmt = detect_format(path)
    if fmt == "csv":
        bb = block_bytes or max(1 << 16, min(chunk_size * _CSV_ROW_BYTES, 1 << 26))
        return CsvSource(path, mapping, bb, None if block_bytes else chunk_size, required)
    block_rows = block_bytes or max(chunk_size, 1 << 16)
    if fmt == "npy":
        return open_npy(path, mapping, block_rows, required)
    if fmt == "mat":
        return _open_mat(path, mapping, block_rows, required)
    if fmt == "mdf":
        from piezo_uio.logs.mdf import open_mdf

        return open_mdf(path, mapping, block_rows, required)
    if fmt == "tdms":
        from piezo_uio.logs.tdms import open_tdms

        return open_tdms(path, mapping, block_rows, required)
    if fmt == "hdf5":
        from piezo_uio.logs.hdf5 import open_hdf5

        return open_hdf5(path, mapping, block_rows, required)
    from piezo_uio.logs.arrow import open_arrow

    return open_arrow(path, fmt, mapping, block_rows, required)
