"""Which reader reads a log: the format from the file's extension, else from its first bytes.

``.csv``, ``.txt``, ``.dat``, ``.tsv`` and ``.gz`` (and ``-``, standard input) are CSV
(:mod:`~piezo_uio.logs.csv_reader`), ``.mat`` is MATLAB v5 (:mod:`~piezo_uio.logs.mat5`) or, when it is an
HDF5 file, v7.3 (:mod:`~piezo_uio.logs.mat73`), ``.npy`` is the binary format (:mod:`~piezo_uio.logs.npy`).
Another extension is read by its magic bytes.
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

__all__ = ["detect_format", "open_source"]

_CSV_EXT = {".csv", ".txt", ".dat", ".tsv"}
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"  # at byte 0, or at 512 after a MATLAB v7.3 file's user block
_CSV_ROW_BYTES = 48  # a CSV row's size as first guessed for the first block (the blocks then measure it)


def _is_hdf5(head: bytes) -> bool:
    """Whether the first bytes ``head`` of a .mat file are those of an HDF5 file (MATLAB v7.3)."""
    return head[512:520] == _HDF5_SIGNATURE or head[:8] == _HDF5_SIGNATURE


def detect_format(path: str) -> str:
    """The format of the log at ``path``: "csv", "mat" or "npy"; LogError when it is none of them."""
    if path == "-":
        return "csv"  # standard input: CSV text
    low = path.lower()
    ext = os.path.splitext(low[:-3] if low.endswith(".gz") else low)[1]
    if low.endswith(".gz"):
        return "csv"
    if ext in _CSV_EXT:
        return "csv"
    if ext == ".mat":
        return "mat"
    if ext == ".npy":
        return "npy"
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError as exc:
        raise os_error(path, "open", exc) from None
    if head.startswith(b"\x93NUMPY"):
        return "npy"
    if head.startswith(b"MATLAB") or head[512:520] == _HDF5_SIGNATURE:
        return "mat"
    raise LogError(f"{path}: unknown log format {ext or '(no extension)'!r} (expected .csv, .mat or .npy)")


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
    return _open_mat(path, mapping, block_rows, required)
