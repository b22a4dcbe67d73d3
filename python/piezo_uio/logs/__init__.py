"""Log files: the schema (t, Uy, Uz, y, z, Fy, Fz), one reader per file format, the time base, writers.

The data path: :mod:`~piezo_uio.logs.formats` picks the reader of a file (:mod:`~piezo_uio.logs.csv_reader`,
:mod:`~piezo_uio.logs.npy`, :mod:`~piezo_uio.logs.mat5`, :mod:`~piezo_uio.logs.mat73`,
:mod:`~piezo_uio.logs.mdf`, :mod:`~piezo_uio.logs.tdms`, :mod:`~piezo_uio.logs.hdf5`,
:mod:`~piezo_uio.logs.arrow`), which yields blocks (:mod:`~piezo_uio.logs.blocks`) in the columns of
:mod:`~piezo_uio.logs.schema`, named by :mod:`~piezo_uio.logs.columns` / :mod:`~piezo_uio.logs.signals`,
in the units of :mod:`~piezo_uio.logs.units`; :mod:`~piezo_uio.logs.reader` checks them against the time
base (:mod:`~piezo_uio.logs.timebase`) and hands them on as :class:`LogChunk`. Outputs:
:mod:`~piezo_uio.logs.writers` (CSV and .npy logs, atomically), :mod:`~piezo_uio.logs.table_writer`
(a table in the format of its extension), :mod:`~piezo_uio.logs.estimate_output` (the
estimate command's file), through :mod:`~piezo_uio.logs.direct_io`; :mod:`~piezo_uio.logs.progress` is the
progress bar. The names below are the public face.
"""

from piezo_uio.logs.blocks import BufferPool
from piezo_uio.logs.columns import parse_column_map
from piezo_uio.logs.estimate_output import ESTIMATE_COLUMNS, EstimateWriter, estimate_header
from piezo_uio.logs.progress import progress
from piezo_uio.logs.reader import LogReader, open_log, read_log
from piezo_uio.logs.schema import NPY_COLUMNS, OPTIONAL, REQUIRED, LogChunk, LogInfo, LogStats
from piezo_uio.logs.writers import (
    AtomicWriter,
    format_csv_block,
    round_significant,
    write_csv_atomic,
    write_log_csv,
    write_npy,
)

__all__ = [
    "REQUIRED",
    "OPTIONAL",
    "NPY_COLUMNS",
    "ESTIMATE_COLUMNS",
    "LogChunk",
    "LogInfo",
    "LogStats",
    "LogReader",
    "open_log",
    "read_log",
    "parse_column_map",
    "BufferPool",
    "write_npy",
    "write_log_csv",
    "AtomicWriter",
    "write_csv_atomic",
    "EstimateWriter",
    "estimate_header",
    "format_csv_block",
    "round_significant",
    "progress",
]
