"""Log-file input and output: CSV, MATLAB .mat (v5 and v7.3) and a binary .npy format, streamed in chunks.

Log contents (DESIGN.md section 4), units s, V, um, mN:

    t            time (s), finite and strictly increasing, uniform sample time
    Uy, Uz       actuator voltages (V)                       -> ``LogChunk.U``     (n, 2)
    y, z         tip displacements (um)                      -> ``LogChunk.delta`` (n, 2)
    Fy, Fz       reference force sensor (mN), optional       -> ``LogChunk.F``     (n, 2) or None

Formats (chosen by the file extension, or by the file's magic bytes for other extensions):

* CSV (``.csv``, ``.txt``, ``.dat``, ``.tsv``, any of them ``.gz``-compressed): one header row with the column
  names, then one row per sample. Lines whose first character is ``#`` are comments, anywhere (also before
  the header); empty lines are skipped. The delimiter is ``,`` (``;`` or tab when the header has no comma).
  Extra columns are ignored (their cells are not even checked). A numeric cell is a decimal number
  (``1``, ``-2.5``, ``.5``, ``1e-3``; spaces and tabs around it allowed), ``nan``/``inf``/``infinity`` in
  any case with an optional sign, or empty (= NaN). Quoted cells are accepted (one line per row).
* MATLAB ``.mat`` v5/v6/v7 (read whole by a strict built-in reader: scipy.io.loadmat can crash the process
  on a corrupt file) and v7.3 (HDF5, read in chunks with h5py):
  one numeric vector per column, named as in the CSV header (row or column vectors, all of one length).
* Binary ``.npy`` (the fast format, see :data:`NPY_COLUMNS`): a 2-D float64 array of shape (n, 5) or (n, 7)
  whose columns are ``t, Uy, Uz, y, z[, Fy, Fz]`` in that order, C order; or a 1-D structured array whose
  field names are the column names (then the column mapping applies). Read through ``np.load(mmap_mode="r")``,
  so only the chunk being processed is in memory. Write one with :func:`write_npy` (streaming), or with
  ``np.save(path, np.column_stack([t, Uy, Uz, y, z]))``; NaN marks invalid samples as in CSV.

CSV parsing: the file is read in byte blocks of whole lines (about ``chunk_size`` rows); a block without
``#`` or quotes is parsed by the compiled parser ``_core.parse_csv_block`` (two threads, the slow path's
grammar and Python's correctly rounded numbers), or, where it refuses the block, by pyarrow's
multithreaded CSV reader (correctly rounded); any other block, or one both refuse, is re-read line by
line with Python's csv module with the same number grammar, which finds the exact line and column of a
problem. pyarrow is optional: without it such blocks take the slow path (same results, about 20x slower).

NaN, inf or empty cells in U, y, z, F are not errors: they are *invalid samples* (``LogChunk.valid`` is
False where U or delta is not finite; the observer holds there) and are counted in ``LogReader.stats``. A
non-finite t is an error. Voltages beyond +-10 V are a warning, collected in ``LogReader.warnings`` (and
logged to the ``piezo_uio.logs.logio`` logger) for the command line to print.

Sample time: estimated from the first :data:`TS_WINDOW` intervals (median of the differences, then the mean
over that window when it is uniform, which is more precise when t is quantised, e.g. absolute time stamps).
Every interval must lie within :data:`UNIFORMITY_TOLERANCE` x Ts of it (a gap or a jitter is an error).
``expected_ts`` that differs by more than ``ts_tolerance`` (relative, 0.1 % by default) is an error naming
both values, unless ``resample=True``: then the log is resampled (streaming) onto the grid
``t0 + k * expected_ts`` (``expected_ts`` or, when not given, the estimated Ts) by linear interpolation
between neighbouring samples; grid points inside a gap longer than 1.5 raw sample times, or
next to an invalid sample, are NaN (invalid); the uniformity check is then off (gaps and jitter are
repaired). A grid point that falls exactly on a sample copies it.

Every problem with the input raises :class:`piezo_uio.errors.LogError` with a one-line message naming the
file and, where there is one, the line (1-based, as in a text editor; for .mat/.npy the sample, 1-based)
and the column. The first error in file order is the one reported, whatever the chunk size.

Output: :class:`AtomicWriter` writes to a temporary file in the target's directory and renames it over the
target only on success (nothing half-written is ever left behind); :class:`EstimateWriter` writes the
``estimate`` command's output (``t, Fy_hat, Fz_hat, y_hat, z_hat, x1..xn, valid``) chunk by chunk through
it, as CSV (values rounded to 9 significant digits, t to 12, :func:`format_csv_block`; the same text comes
from the compiled formatter ``_core.format_estimate_csv`` / ``format_estimate_rows``, used for 1..12 digits)
or, for a ``.npy`` path, in the binary format (:meth:`EstimateWriter.write_rows` writes the rows of
``Estimator.run_rows`` as they are). :func:`progress` is the tqdm progress bar (quiet when stderr is not a terminal).

Bounds (:mod:`piezo_uio.limits`, docs/robustness.md): a CSV line longer than ``MAX_LINE_BYTES`` (1 MiB) is
an error naming the line (reading is linear in the file size whatever the content: NUL tails, CR-only
line ends, /dev/zero); a MATLAB v5 log's wanted variables may hold ``MAT5_MAX_BYTES`` (512 MiB) as float64,
checked from their headers before anything is inflated, and variables not wanted are never inflated.
The path ``-`` reads a CSV log from standard input. One file column may take one role only.

Chunks: :meth:`LogReader.iter_chunks` yields :class:`LogChunk` of at most ``chunk_size`` samples (sizes
vary; ``first_row`` gives each chunk's position). Memory stays at a few chunks whatever the file size
(except MATLAB v5 files, whose wanted variables are read whole; use v7.3, CSV or .npy for very long logs).
"""

from __future__ import annotations

import csv
import errno
import gzip
import io
import logging
import math
import mmap
import os
import re
import sys
from dataclasses import dataclass, field
from typing import IO, Any, Iterable, Iterator, Mapping, Sequence

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.files.atomic import AtomicWriter as _AtomicWriter
from piezo_uio.limits import MAT5_MAX_BYTES, MAX_LINE_BYTES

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

REQUIRED: tuple[str, ...] = ("t", "Uy", "Uz", "y", "z")
OPTIONAL: tuple[str, ...] = ("Fy", "Fz")
ALL_COLUMNS: tuple[str, ...] = REQUIRED + OPTIONAL
#: Column order of the binary .npy format (2-D float64 array, 5 or 7 columns).
NPY_COLUMNS: tuple[str, ...] = ALL_COLUMNS
#: Leading columns of the estimate output; then x1..xn and valid.
ESTIMATE_COLUMNS: tuple[str, ...] = ("t", "Fy_hat", "Fz_hat", "y_hat", "z_hat")

VOLTAGE_LIMIT = 10.0  #: |U| beyond this (V) is reported as a warning
TS_WINDOW = 10_000  #: number of intervals at the start of the log used to estimate the sample time
UNIFORMITY_TOLERANCE = 0.5  #: every interval must be within this fraction of Ts of Ts
_GAP_FACTOR = 1.5  #: when resampling, raw intervals longer than this x Ts are gaps (NaN)

_CSV_EXT = {".csv", ".txt", ".dat", ".tsv"}


def _quiet_fp(func: Any) -> Any:
    """Run ``func`` with numpy floating-point warnings off (inf - inf, overflowing sums of huge values)."""
    import functools

    @functools.wraps(func)
    def wrapper(*args: Any, **kw: Any) -> Any:
        with np.errstate(all="ignore"):
            return func(*args, **kw)

    return wrapper
_LOG = logging.getLogger("piezo_uio.logs.logio")
_LOG.addHandler(logging.NullHandler())  # silent unless the application configures logging

# A numeric cell, as the fast parsers (the compiled one, pyarrow) accept it; the slow path uses the same
# grammar, so that the result never depends on which parser saw a line.
_NUM_RE = re.compile(  # ASCII digits only (re.ASCII: "\d" would match full-width and other Unicode digits)
    r"[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|(?i:inf|infinity)|(?i:nan)(?:\([A-Za-z0-9_]*\))?)",
    re.ASCII,
)


# --------------------------------------------------------------------------------------------- data types
@dataclass
class LogChunk:
    """A block of consecutive samples (float64 arrays).

    t (n,) s; U (n, 2) [Uy, Uz] V; delta (n, 2) [y, z] um; F (n, 2) [Fy, Fz] mN or None when the log has no
    force column (a missing one of the two is NaN); first_row: 0-based index of the first sample in the log
    (after resampling, in the resampled sequence); lines (n,) int64 1-based source line numbers for CSV
    (None for other formats and after resampling).
    """

    t: np.ndarray
    U: np.ndarray
    delta: np.ndarray
    F: np.ndarray | None
    first_row: int
    lines: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def valid(self) -> np.ndarray:
        """(n,) bool: True where U and delta are all finite (the observer's input is usable)."""
        return np.isfinite(self.U).all(axis=1) & np.isfinite(self.delta).all(axis=1)


@dataclass
class LogInfo:
    """What is known about a log after :func:`open_log` (before the data are streamed).

    format: "csv", "mat-v5", "mat-v7.3" or "npy"; n_samples: exact count, or None for CSV before the end
    (``n_samples_estimate`` is then from the file size); sample_time: of the data as yielded (the expected
    one when resampled); raw_sample_time: estimated from the file; columns: canonical name -> name in the
    file for every column found; has_force: whether Fy or Fz exists.
    """

    path: str
    format: str
    n_samples: int | None
    n_samples_estimate: int
    sample_time: float
    raw_sample_time: float
    t_start: float
    has_force: bool
    columns: dict[str, str]
    resampled: bool = False


@dataclass
class LogStats:
    """Counts over the samples yielded so far (complete once the reader is exhausted)."""

    n_samples: int = 0
    n_invalid: int = 0  #: samples where U or delta is not finite (valid == 0)
    non_finite: dict[str, int] = field(default_factory=dict)  #: column -> count of NaN/inf values
    over_voltage: dict[str, int] = field(default_factory=dict)  #: Uy/Uz -> count of |U| > 10 V
    max_abs_voltage: dict[str, float] = field(default_factory=dict)
    duration: float = 0.0  #: t_last - t_first (s)


# -------------------------------------------------------------------------------------- column mapping
def parse_column_map(text: str | Mapping[str, str] | None) -> dict[str, str]:
    """Parse ``"y=disp_y,Uy=V1"`` into ``{"y": "disp_y", "Uy": "V1"}`` (canonical name -> name in the file).

    A dict is validated the same way. Raises LogError on an unknown canonical name, a canonical name or a
    file column given twice, or an empty part, quoting the offending text.
    """
    if text is None:
        return {}
    if isinstance(text, Mapping):
        items = [(str(k), str(v), f"{k}={v}") for k, v in text.items()]
    else:
        if not isinstance(text, str):
            raise LogError(f"column mapping: expected a string like 'y=disp_y,Uy=V1', got {text!r}")
        if not text.strip():
            return {}
        items = []
        for part in text.split(","):
            if part.count("=") != 1:
                raise LogError(f"column mapping {text!r}: {part!r} is not of the form NAME=COLUMN")
            key, value = part.split("=")
            items.append((key.strip(), value.strip(), part))
    result: dict[str, str] = {}
    for key, value, part in items:
        if not key or not value:
            raise LogError(f"column mapping: empty name in {part!r}")
        if key not in ALL_COLUMNS:
            raise LogError(
                f"column mapping: unknown column {key!r} in {part!r} (known: {', '.join(ALL_COLUMNS)})"
            )
        if key in result:
            raise LogError(f"column mapping: {key!r} is given twice ({part!r})")
        if value in result.values():
            raise LogError(f"column mapping: file column {value!r} is mapped twice ({part!r})")
        result[key] = value
    return result


def _resolve_columns(found: Sequence[str], mapping: Mapping[str, str], where: str,
                     required: Sequence[str] = REQUIRED) -> dict[str, int]:
    """Canonical name -> index into ``found``; LogError naming what is missing and what was found."""
    index: dict[str, list[int]] = {}
    for i, name in enumerate(found):
        index.setdefault(name, []).append(i)
    result: dict[str, int] = {}
    missing = []
    for canon in ALL_COLUMNS:
        name = mapping.get(canon, canon)
        hits = index.get(name, [])
        if len(hits) > 1:
            raise LogError(f"{where}: column {name!r} appears {len(hits)} times")
        if hits:
            result[canon] = hits[0]
        elif canon in required or canon in mapping:
            missing.append(name if name == canon else f"{name} (for {canon})")
    if missing:
        shown = ", ".join(repr(c) for c in found[:30]) + (", ..." if len(found) > 30 else "")
        raise LogError(f"{where}: missing column(s) {', '.join(missing)}; columns found: {shown or 'none'}")
    roles: dict[int, str] = {}
    for canon, i in result.items():  # one file column, one role (--columns y=z would read z as y and as z)
        if i in roles:
            raise LogError(f"{where}: column {found[i]!r} would be read as both {roles[i]} and {canon}; map "
                           f"{canon if canon in mapping else roles[i]} to another column")
        roles[i] = canon
    return result


# ----------------------------------------------------------------------------------------- raw sources
@dataclass
class _Raw:
    """A block of samples as the sources produce them (F is None when the log has no force column)."""

    t: np.ndarray
    U: np.ndarray
    delta: np.ndarray
    F: np.ndarray | None
    lines: np.ndarray | None
    all_valid: bool | None = None  # U and delta all finite (set by the checks; None: unknown)
    summary: tuple | None = None  # _core.block_summary of the block (see _summary)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def head(self, k: int) -> "_Raw":
        return _Raw(self.t[:k], self.U[:k], self.delta[:k], None if self.F is None else self.F[:k],
                    None if self.lines is None else self.lines[:k])

    def part(self, a: int, b: int) -> "_Raw":
        return _Raw(self.t[a:b], self.U[a:b], self.delta[a:b], None if self.F is None else self.F[a:b],
                    None if self.lines is None else self.lines[a:b], True if self.all_valid else None)

    @staticmethod
    def concat(parts: list["_Raw"]) -> "_Raw":
        if len(parts) == 1:
            return parts[0]
        p0 = parts[0]
        return _Raw(
            np.concatenate([p.t for p in parts]), np.concatenate([p.U for p in parts]),
            np.concatenate([p.delta for p in parts]),
            None if p0.F is None else np.concatenate([p.F for p in parts]),  # type: ignore[misc]
            None if p0.lines is None else np.concatenate([p.lines for p in parts]),  # type: ignore[misc]
        )


def _summary(raw: _Raw) -> tuple:
    """``_core.block_summary`` of ``raw``, computed once per block: (min and max interval within the block,
    U finite, delta finite, F finite, min U, max U)."""
    if raw.summary is None:
        from piezo_uio import _core

        raw.summary = _core.block_summary(raw.t, raw.U, raw.delta, raw.F)
    return raw.summary


def _interval_range(raw: _Raw, prev_t: float | None) -> tuple[float, float]:
    """Smallest and largest sample interval of ``raw``, the first one from ``prev_t`` (the previous block's
    last time) when given; NaN for both when an interval is not a number."""
    dmin, dmax = _summary(raw)[:2]
    if prev_t is not None:
        d0 = float(raw.t[0]) - float(prev_t)
        dmin, dmax = (math.nan, math.nan) if math.isnan(d0) else (min(dmin, d0), max(dmax, d0))
    return dmin, dmax


def _empty_raw(n: int, force: bool, lines: bool) -> _Raw:
    return _Raw(np.empty(n), np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2)) if force else None,
                np.empty(n, dtype=np.int64) if lines else None)


def _raw_targets(raw: _Raw) -> dict[str, np.ndarray]:
    """Canonical column name -> the 1-D view of ``raw`` it is stored in."""
    out = {"t": raw.t, "Uy": raw.U[:, 0], "Uz": raw.U[:, 1], "y": raw.delta[:, 0], "z": raw.delta[:, 1]}
    if raw.F is not None:
        out["Fy"] = raw.F[:, 0]
        out["Fz"] = raw.F[:, 1]
    return out


class _Pending(Exception):
    """Carries a LogError found by a source after ``raw`` rows that are still to be checked."""

    def __init__(self, error: LogError, raw: _Raw | None):
        super().__init__(str(error))
        self.error = error
        self.raw = raw


def _shorten(text: str, n: int = 40) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."


def _cell_value(text: str) -> float | None:
    """The slow path's numeric-cell grammar (identical to the fast parser's); None if not a number."""
    if text == "":
        return math.nan
    s = text.strip(" \t")
    if not _NUM_RE.fullmatch(s):
        return None
    low = s.lower()
    if "nan" in low:  # nan, nan(...)
        return math.nan
    return float(s)


def _compiled_csv_parser() -> Any:
    """``_core.parse_csv_block``, or None when the extension is missing or was built without it."""
    try:
        from piezo_uio import _core
    except ImportError:  # pragma: no cover - the extension is always built with the package
        return None
    return getattr(_core, "parse_csv_block", None)


class _CsvSource:
    """Streams a CSV log in byte blocks; each block parsed by the compiled parser or pyarrow, or line by
    line on any doubt.

    The bytes live in one reused bytearray ``ba``; the unparsed data is ``ba[lo:n]``.
    """

    format = "csv"

    def __init__(self, path: str, mapping: Mapping[str, str], block_bytes: int, target_rows: int | None = None,
                 required: Sequence[str] = REQUIRED):
        self.path = path
        self.target_rows = target_rows  # adapt block_bytes so that a block holds about this many rows
        try:
            # unbuffered (readinto fills the big buffer directly): closing it from another thread never waits
            # for a read blocked on a pipe
            if path == "-":  # standard input (a duplicate of it, closed at the end like a file)
                self.f = os.fdopen(os.dup(sys.stdin.fileno()), "rb", buffering=0)
                self.size = 0
            elif path.lower().endswith(".gz"):
                self.f: IO[bytes] = gzip.open(path, "rb")  # type: ignore[assignment]
                self.size = 0
            else:
                self.f = open(path, "rb", buffering=0)
                self.size = os.fstat(self.f.fileno()).st_size
        except OSError as exc:
            raise LogError(f"{path}: cannot open: {exc.strerror or exc}") from None
        self.block_bytes = max(1, int(block_bytes))
        self.ba = bytearray(max(self.block_bytes, 1 << 16) + (1 << 16))
        self.lo = 0
        self.n = 0
        self.eof = False
        self.line_no = 1  # line number of the line starting at ba[lo]
        self.consumed = 0  # bytes of the file before ba[lo]
        self.rows_parsed = 0
        self.bytes_parsed = 0
        try:
            self._read_header(mapping, required)
        except BaseException:
            self.f.close()
            raise

    # -- low-level reading
    def _fill(self, want: int) -> None:
        """Read until ``ba[lo:n]`` holds ``want`` bytes or the file ends (compacting / growing ``ba``)."""
        while not self.eof and self.n - self.lo < want:
            if self.lo and (self.n == len(self.ba) or self.lo > len(self.ba) // 2):
                k = self.n - self.lo
                self.ba[:k] = self.ba[self.lo:self.n]
                self.lo, self.n = 0, k
            if self.n == len(self.ba):
                self._grow(len(self.ba) + max(1 << 16, want - (self.n - self.lo)))
            try:
                with memoryview(self.ba) as mv:
                    got = self.f.readinto(mv[self.n:])  # type: ignore[attr-defined]
            except (OSError, EOFError, gzip.BadGzipFile) as exc:
                raise LogError(f"{self.path}: cannot read: {exc}") from None
            if not got:
                self.eof = True
            else:
                self.n += got

    def _grow(self, size: int) -> None:
        """A bigger buffer. A new bytearray, not a resize: pyarrow may still hold a view of the old one
        (released asynchronously), and a bytearray with live views cannot be resized."""
        k = self.n - self.lo
        new = bytearray(size - self.lo) if self.lo else bytearray(size)
        new[:k] = self.ba[self.lo:self.n]
        self.ba, self.lo, self.n = new, 0, k

    def _line_end(self, start: int) -> int:
        """Index of the newline ending the line that starts at ``ba[lo]`` (line ``line_no``), searched from
        ``start`` (>= lo; -1 at the end of the file). Each byte is searched once and the buffer grows
        geometrically (linear time whatever the content); a line longer than :data:`MAX_LINE_BYTES` is a
        LogError naming it (a file without line breaks: a NUL tail, CR-only line ends, /dev/zero)."""
        off = start - self.lo  # where to search from, relative to lo (lo moves when the buffer is compacted)
        while True:
            pos = self.ba.find(b"\n", self.lo + off, self.n)
            if pos >= 0:
                return pos
            off = self.n - self.lo
            if off > MAX_LINE_BYTES:
                head = bytes(self.ba[self.lo:self.lo + min(off, 1 << 16)])
                why = ("the line ends are CR only: convert them to LF or CR LF" if b"\r" in head else
                       "binary data or a NUL-filled tail: a preallocated log that was never finished?"
                       if b"\x00" in head else "no line break")
                raise LogError(f"{self.path}: line {self.line_no}: longer than {MAX_LINE_BYTES} bytes, the "
                               f"longest line a log may have ({why})")
            if self.eof:
                return -1
            self._fill(off + max(1 << 16, off // 2))

    def _read_header(self, mapping: Mapping[str, str], required: Sequence[str] = REQUIRED) -> None:
        first = True
        while True:
            end = self._line_end(self.lo)
            if end < 0:
                if self.lo == self.n:
                    raise LogError(f"{self.path}: empty file (no header row)")
                end = self.n
            raw = bytes(self.ba[self.lo:end])
            self.consumed += min(end + 1, self.n) - self.lo
            self.lo = min(end + 1, self.n)
            lineno = self.line_no
            self.line_no += 1
            if first and raw.startswith(b"\xef\xbb\xbf"):
                raw = raw[3:]
            first = False
            if raw.endswith(b"\r"):
                raw = raw[:-1]
            if not raw or raw[:1] == b"#":
                continue
            break
        if b"\x00" in raw:
            raise LogError(f"{self.path}: line {lineno}: not a text CSV file (binary data in the header)")
        text = raw.decode("utf-8", errors="replace")
        self.delimiter = "," if "," in text else ";" if ";" in text else "\t" if "\t" in text else ","
        try:
            names = next(csv.reader([text], delimiter=self.delimiter))
        except (csv.Error, StopIteration) as exc:
            raise LogError(f"{self.path}: line {lineno}: malformed header row ({exc})") from None
        self.names = [n.strip() for n in names]
        self.header_line = lineno
        where = f"{self.path}: line {lineno} (header)"
        self.col_index = _resolve_columns(self.names, mapping, where, required)
        self.columns = {c: self.names[i] for c, i in self.col_index.items()}
        self.has_force = "Fy" in self.columns or "Fz" in self.columns
        self.n_fields = len(self.names)
        self.col_fields = [self.col_index.get(c, -1) for c in ALL_COLUMNS]  # for _core.parse_csv_block
        self.pool = BufferPool(7)  # the compiled parser's output blocks
        self._rows_hint = 0  # rows of a pool buffer: room above the largest block so far
        self.header_end = self.consumed

    # -- blocks
    def blocks(self) -> Iterator[_Raw]:
        """Yield parsed blocks; raise _Pending(error, rows before it) on the first bad line."""
        any_rows = False
        try:
            while True:
                self._fill(self.block_bytes)
                if self.lo == self.n:
                    break
                lim = min(self.n, self.lo + self.block_bytes)
                cut = self.ba.rfind(b"\n", self.lo, lim)
                if cut < 0:
                    cut = self._line_end(lim)
                if cut < 0:  # last line without a newline
                    if self.n == len(self.ba):
                        self._grow(len(self.ba) + 16)
                    self.ba[self.n:self.n + 1] = b"\n"
                    self.n += 1
                    cut = self.n - 1
                lo, end = self.lo, cut + 1
                first_line = self.line_no
                raw, nl = self._parse_block(lo, end, first_line)
                self.line_no += nl
                self.consumed += end - lo
                self.lo = end
                self.rows_parsed += len(raw)
                self.bytes_parsed += end - lo
                if self.target_rows and len(raw) > 1000:
                    bpr = (end - lo) / len(raw)
                    self.block_bytes = max(1 << 16, min(int(self.target_rows * bpr * 0.97), 1 << 28))
                if len(raw):
                    any_rows = True
                    yield raw
        except _Pending as p:
            if p.raw is not None and len(p.raw):
                any_rows = True
            raise
        finally:
            self.f.close()
        if not any_rows:
            raise LogError(f"{self.path}: no data rows after the header (line {self.header_line})")

    def _parse_block(self, lo: int, end: int, first_line: int) -> tuple[_Raw, int]:
        """Parse ``ba[lo:end]`` (whole lines); returns the rows and the number of lines in the block."""
        ba = self.ba
        # The compiled parser first: it checks the simple form itself (every line a data row: no comment,
        # quote, blank line or bare CR), so the scans below are paid only when it refuses the block.
        raw = self._parse_compiled(lo, end)
        if raw is None:
            # pyarrow when every line is a row for it: no comments, no quotes, no bare CR (a line break
            # for pyarrow, not for us). Then rows == lines; a blank line is a row of nulls, and a null t
            # sends the block to the slow path (which skips blank lines and reports a bad t).
            simple = ba.find(b"#", lo, end) < 0 and ba.find(b'"', lo, end) < 0
            if simple and ba.find(b"\r", lo, end) >= 0:
                simple = (ba.count(b"\r", lo, end) == ba.count(b"\r\n", lo, end)
                          and ba.find(b"\n\r\n", lo, end) < 0 and not ba.startswith(b"\r\n", lo, end))
            if simple:
                raw = self._parse_arrow(lo, end)
        if raw is not None:
            raw.lines = np.arange(first_line, first_line + len(raw), dtype=np.int64)
            return raw, len(raw)
        block = bytes(ba[lo:end])
        return self._parse_slow(block, first_line), block.count(b"\n")

    def _parse_compiled(self, lo: int, end: int) -> _Raw | None:
        """The rows of ``ba[lo:end]`` by the compiled parser (the slow path's grammar and numbers, exactly),
        or None when it is missing or refuses the block. The rows land in a reused (rows, 7) buffer; t, U,
        delta and F are column views of it (the reader's checks run over them in one compiled pass)."""
        parse = _compiled_csv_parser()
        if parse is None:
            return None
        want = self._rows_hint
        a = parse(self.ba, lo, end, self.col_fields, self.n_fields, self.delimiter, 2,
                  self.pool.get(want) if want else None)
        if a is None:
            return None
        if a.shape[0] > self._rows_hint:  # room for 25 % more, in whole 4096-row steps (few reallocations)
            self._rows_hint = -(-int(a.shape[0] * 1.25) // 4096) * 4096
        return _Raw(a[:, 0], a[:, 1:3], a[:, 3:5], a[:, 5:7] if self.has_force else None, None)

    def _parse_arrow(self, lo: int, end: int) -> _Raw | None:
        try:
            import pyarrow as pa
            import pyarrow.csv as pacsv
        except ImportError:  # pragma: no cover - without pyarrow every block takes the (slow) Python path
            return None

        names = [f"c{i}" for i in range(self.n_fields)]
        wanted = {c: f"c{i}" for c, i in self.col_index.items()}
        mv = memoryview(self.ba)[lo:end]
        buf = pa.py_buffer(mv)
        try:
            table = pacsv.read_csv(
                buf,
                read_options=pacsv.ReadOptions(column_names=names, block_size=1 << 22),
                parse_options=pacsv.ParseOptions(delimiter=self.delimiter, quote_char=False,
                                                 newlines_in_values=False, ignore_empty_lines=False),
                convert_options=pacsv.ConvertOptions(
                    include_columns=list(wanted.values()),
                    column_types={v: pa.float64() for v in wanted.values()},
                    null_values=[""],
                    strings_can_be_null=False,
                ),
            )
        except (pa.ArrowException, ValueError):
            return None
        finally:
            del buf
            try:
                mv.release()
            except BufferError:  # pragma: no cover - pyarrow still holds it; freed with the table
                pass
        nrows = table.num_rows
        if table.column(wanted["t"]).null_count:  # a blank line or an empty t: let the slow path judge
            return None
        raw = _empty_raw(nrows, self.has_force, False)
        for canon, target in _raw_targets(raw).items():
            if canon not in wanted:
                target[:] = np.nan
                continue
            off = 0
            for chunk in table.column(wanted[canon]).chunks:
                k = len(chunk)
                vals = chunk.to_numpy(zero_copy_only=False) if chunk.null_count == 0 else \
                    chunk.fill_null(math.nan).to_numpy(zero_copy_only=False)
                target[off:off + k] = vals
                off += k
        return raw

    def _parse_slow(self, block: bytes, first_line: int) -> _Raw:
        order = [c for c in ALL_COLUMNS if c in self.col_index]
        wanted = [(self.col_index[c], c) for c in order]
        rows: list[list[float]] = []
        lines: list[int] = []
        error: LogError | None = None
        parts = block.split(b"\n")
        parts.pop()  # the block ends with a newline
        for k, raw in enumerate(parts):
            lineno = first_line + k
            if raw.endswith(b"\r"):
                raw = raw[:-1]
            if len(raw) > MAX_LINE_BYTES:  # (comments included)
                error = LogError(f"{self.path}: line {lineno}: longer than {MAX_LINE_BYTES} bytes, the longest "
                                 "line a log may have")
                break
            if not raw or raw[:1] == b"#":
                continue
            text = raw.decode("utf-8", errors="replace").replace("\x00", "\ufffd")
            try:
                fields = next(csv.reader([text], delimiter=self.delimiter, strict=False))
            except (csv.Error, StopIteration) as exc:
                error = LogError(f"{self.path}: line {lineno}: malformed CSV row ({exc})")
                break
            if len(fields) != self.n_fields:
                kind = "short row" if len(fields) < self.n_fields else "long row"
                error = LogError(
                    f"{self.path}: line {lineno}: {kind}: expected {self.n_fields} fields "
                    f"(as in the header), found {len(fields)}"
                )
                break
            row = []
            for i, canon in wanted:
                value = _cell_value(fields[i])
                if value is None:
                    error = LogError(
                        f"{self.path}: line {lineno}, column {self.names[i]}: not a number: "
                        f"{_shorten(fields[i])!r}"
                    )
                    break
                row.append(value)
            if error is not None:
                break
            rows.append(row)
            lines.append(lineno)
        n = len(rows)
        data = np.array(rows, dtype=np.float64).reshape(n, len(order))
        raw = _empty_raw(n, self.has_force, False)
        raw.lines = np.array(lines, dtype=np.int64)
        for canon, target in _raw_targets(raw).items():
            target[:] = data[:, order.index(canon)] if canon in order else np.nan
        if error is not None:
            raise _Pending(error, raw)
        return raw


def _as_vector(value: Any, name: str, where: str) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        raise LogError(f"{where}: variable {name!r} is not a real numeric vector (type {arr.dtype})")
    if arr.ndim > 1 and sum(1 for s in arr.shape if s != 1) > 1:
        raise LogError(f"{where}: variable {name!r} is not a vector (shape {arr.shape})")
    return arr.reshape(-1)


class _ArraySource:
    """Column vectors (in memory or memory-mapped / HDF5 datasets) read block by block."""

    def __init__(self, path: str, fmt: str, columns: dict[str, Any], names: dict[str, str],
                 block_rows: int, closer: Any = None, release: Any = None):
        self.path = path
        self.release = release  # release(start, stop): the rows are consumed (memory-mapped pages dropped)
        self.format = fmt
        self.vectors = columns  # canonical -> 1-D array-like
        self.columns = names  # canonical -> name in the file
        self.has_force = "Fy" in names or "Fz" in names
        self.block_rows = max(1, int(block_rows))
        self.closer = closer
        lengths = {c: int(v.shape[0]) for c, v in columns.items()}
        if len(set(lengths.values())) > 1:
            shown = ", ".join(f"{names[c]} ({n})" for c, n in lengths.items())
            raise LogError(f"{path}: variables have different lengths: {shown}")
        self.n = next(iter(lengths.values()))
        if self.n == 0:
            raise LogError(f"{path}: no samples (the variables are empty)")

    def blocks(self) -> Iterator[_Raw]:
        try:
            for start in range(0, self.n, self.block_rows):
                stop = min(self.n, start + self.block_rows)
                raw = _empty_raw(stop - start, self.has_force, False)
                for canon, target in _raw_targets(raw).items():
                    vec = self.vectors.get(canon)
                    target[:] = np.nan if vec is None else vec[start:stop]
                if self.release is not None:
                    self.release(start, stop)
                yield raw
        except LogError:
            raise
        except Exception as exc:  # a truncated or corrupt HDF5 / memory-mapped file
            raise LogError(f"{self.path}: cannot read: {_shorten(str(exc) or type(exc).__name__, 80)}") from None
        finally:
            self.close()

    def close(self) -> None:
        if self.closer is not None:
            try:
                self.closer()
            except Exception:  # pragma: no cover - closing a file that is already gone
                pass
            self.closer = None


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


def _open_npy(path: str, mapping: Mapping[str, str], block_rows: int,
              required: Sequence[str] = REQUIRED) -> _ArraySource:
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except Exception as exc:  # a corrupt header raises assorted types (ValueError, TokenError, ...)
        raise LogError(f"{path}: not a readable .npy file ({_shorten(str(exc) or type(exc).__name__, 80)})") from None
    if not isinstance(arr, np.ndarray):
        raise LogError(f"{path}: not a .npy array file")
    if arr.dtype.names:
        if arr.ndim != 1:
            raise LogError(f"{path}: a structured .npy log must be 1-D (shape {arr.shape})")
        names = list(arr.dtype.names)
        idx = _resolve_columns(names, mapping, path, required)
        vecs = {}
        for c, i in idx.items():
            if arr.dtype[names[i]].kind not in "biuf" or arr.dtype[names[i]].shape:
                raise LogError(f"{path}: field {names[i]!r} is not a real number")
            vecs[c] = arr[names[i]]
        return _ArraySource(path, "npy", vecs, {c: names[i] for c, i in idx.items()}, block_rows,
                            release=_mmap_releaser(arr))
    if arr.ndim != 2 or arr.shape[1] not in (5, 7) or arr.dtype.kind not in "biuf":
        raise LogError(
            f"{path}: a .npy log must be a real (n, 5) or (n, 7) array with columns "
            f"{', '.join(NPY_COLUMNS)} (got shape {arr.shape}, type {arr.dtype})"
        )
    if mapping:
        raise LogError(f"{path}: a column mapping cannot be used with a plain (n, k) .npy log")
    if arr.dtype == np.float64 and arr.flags.c_contiguous and isinstance(arr, np.memmap):
        # the common case (what write_npy and estimate write): read blocks with readinto into reused
        # buffers; the columns are views of them (no copies, no page faults of a mapping)
        src = _NpyBlocks(path, int(arr.offset), arr.shape[0], arr.shape[1], block_rows)
        del arr
        return src
    vecs = {c: arr[:, j] for j, c in enumerate(NPY_COLUMNS[: arr.shape[1]])}
    return _ArraySource(path, "npy", vecs, {c: c for c in vecs}, block_rows, release=_mmap_releaser(arr))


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
        self.pool = BufferPool(k)
        try:
            self.f: IO[bytes] | None = open(path, "rb", buffering=0)
            self.f.seek(offset)
        except OSError as exc:
            raise LogError(f"{path}: cannot open: {exc.strerror or exc}") from None

    def blocks(self) -> Iterator[_Raw]:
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
                blk = buf[:rows]
                yield _Raw(blk[:, 0], blk[:, 1:3], blk[:, 3:5], blk[:, 5:7] if self.has_force else None, None)
        except OSError as exc:
            raise LogError(f"{self.path}: cannot read: {exc.strerror or exc}") from None
        finally:
            self.close()

    def close(self) -> None:
        if self.f is not None:
            self.f.close()
            self.f = None


# MAT v5 data types and classes (MATLAB "MAT-File Format", level 5): only what numeric vectors need.
_MI_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 9: "f8", 12: "i8", 13: "u8"}
_MX_NUMERIC = set(range(6, 16))  # double, single, int8 .. uint64
_MX_NAMES = {1: "cell", 2: "struct", 3: "object", 4: "char", 5: "sparse", 16: "function", 17: "opaque"}


class _Mat5Error(Exception):
    """Internal: the file is not a well-formed MAT v5 file (turned into a LogError by the caller)."""


def _mat5_tag(buf: bytes, pos: int, end: int, bo: str) -> tuple[int, int, int, int]:
    """(type, nbytes, data start, next element) of the data element at ``pos``; checks the bounds."""
    if pos + 8 > end:
        raise _Mat5Error(f"truncated data element at byte {pos}")
    first, second = np.frombuffer(buf, dtype=bo + "u4", count=2, offset=pos)
    first, second = int(first), int(second)
    if first >> 16:  # small data element: type and size in the first word, data in the second
        typ, nbytes = first & 0xFFFF, first >> 16
        if nbytes > 4:
            raise _Mat5Error(f"bad small data element at byte {pos}")
        return typ, nbytes, pos + 4, pos + 8
    start = pos + 8
    if start + second > end:
        raise _Mat5Error(f"data element at byte {pos} runs past the end ({second} bytes)")
    return first, second, start, start + second + (-second % 8)


def _mat5_matrix(buf: bytes, start: int, end: int, bo: str) -> tuple[str, Any]:
    """Parse an miMATRIX body: (name, float64 array, or a string naming a non-numeric type)."""
    typ, n, p, pos = _mat5_tag(buf, start, end, bo)  # array flags
    if typ != 6 or n != 8:
        raise _Mat5Error("bad array flags")
    flags = int(np.frombuffer(buf, dtype=bo + "u4", count=1, offset=p)[0])
    cls, complex_ = flags & 0xFF, bool(flags & 0x0800)
    typ, n, p, pos = _mat5_tag(buf, pos, end, bo)  # dimensions
    if typ != 5 or n % 4 or n == 0:
        raise _Mat5Error("bad dimensions")
    dims = tuple(int(d) for d in np.frombuffer(buf, dtype=bo + "i4", count=n // 4, offset=p))
    if any(d < 0 for d in dims):
        raise _Mat5Error("negative dimension")
    typ, n, p, pos = _mat5_tag(buf, pos, end, bo)  # name
    if typ not in (1, 2):
        raise _Mat5Error("bad array name")
    name = bytes(buf[p:p + n]).decode("latin1")
    if cls not in _MX_NUMERIC:
        return name, _MX_NAMES.get(cls, f"class {cls}")
    if complex_:
        return name, "complex"
    typ, n, p, pos = _mat5_tag(buf, pos, end, bo)  # real part
    dt = _MI_DTYPES.get(typ)
    if dt is None:
        raise _Mat5Error(f"bad data type {typ} of {name!r}")
    count = int(np.prod(dims, dtype=np.int64))
    if n != count * np.dtype(dt).itemsize:
        raise _Mat5Error(f"{name!r}: {n} data bytes for {dims} elements")
    data = np.frombuffer(buf, dtype=bo + dt, count=count, offset=p).astype(np.float64)
    return name, data.reshape(dims[::-1]).T


def _read_mat5(path: str, wanted: set[str]) -> tuple[list[str], dict[str, Any]]:
    """Names of all variables, and the wanted ones (numeric arrays, or a string naming their type).

    A strict reader of MAT v5 (also v6/v7, compressed) files: every size is checked against the file, so
    that a corrupt file is a clean error (scipy.io.loadmat can crash the process on some corrupt files).
    Bounded: the file is read element by element; of a compressed element only its header is inflated
    until its name, class and dimensions are known; a wanted variable is inflated only when its declared
    size fits :data:`MAT5_MAX_BYTES` (with the others wanted), and never beyond that declared size (a
    stream that inflates further is refused). Variables not wanted are skipped without inflating them.
    """
    import zlib

    try:
        f = open(path, "rb")
    except OSError as exc:
        raise _Mat5Error(f"cannot open: {exc.strerror or exc}") from None
    with f:
        size = os.fstat(f.fileno()).st_size
        header = f.read(128)
        if len(header) < 128:
            raise _Mat5Error("shorter than the 128-byte header")
        marker = header[126:128]
        if marker == b"IM":
            bo = "<"
        elif marker == b"MI":
            bo = ">"
        else:
            raise _Mat5Error("no MAT v5 header (MATLAB v4 files are not supported)")
        names: list[str] = []
        found: dict[str, Any] = {}
        budget = MAT5_MAX_BYTES  # float64 bytes of the wanted variables still allowed
        pos = 128
        while pos < size:
            f.seek(pos)
            tag = f.read(8)
            if len(tag) < 8:
                break  # trailing padding
            typ, n = _mat5_tag_sizes(tag, bo)
            if tag[:4] != b"\0\0\0\0" and int(np.frombuffer(tag, dtype=bo + "u4", count=1)[0]) >> 16:
                nxt = pos + 8  # a small data element (data in the tag)
            else:
                if pos + 8 + n > size:
                    raise _Mat5Error(f"data element at byte {pos} runs past the end ({n} bytes)")
                nxt = pos + 8 + n + (-n % 8)
            if typ == 15:  # miCOMPRESSED: zlib data holding one element
                nxt = pos + 8 + n
                d = zlib.decompressobj()
                comp_left = n

                def more(k: int, _d=d) -> bytearray:
                    """Up to k more inflated bytes (fewer at the end of the stream)."""
                    nonlocal comp_left
                    out = bytearray()
                    try:
                        if _d.unconsumed_tail:
                            out += _d.decompress(_d.unconsumed_tail, k)
                        while len(out) < k and (comp_left > 0 or _d.unconsumed_tail):
                            if _d.unconsumed_tail:
                                out += _d.decompress(_d.unconsumed_tail, k - len(out))
                                continue
                            piece = f.read(min(comp_left, 1 << 20))
                            if not piece:
                                raise _Mat5Error(f"compressed element at byte {pos} runs past the end")
                            comp_left -= len(piece)
                            out += _d.decompress(piece, k - len(out))
                    except zlib.error as exc:
                        raise _Mat5Error(f"bad compressed data at byte {pos} ({exc})") from None
                    return out

                head = more(8)
                if len(head) < 8:
                    raise _Mat5Error(f"bad compressed element at byte {pos}")
                ityp, inb = _mat5_tag_sizes(head, bo)
                if ityp != 14:
                    pos = nxt
                    continue
                # the miMATRIX header (flags, dimensions, name) is at most a few hundred bytes
                body = head + more(min(inb, 4096))
                name, cls, complex_, dims = _mat5_header(body, 8, len(body), bo, complete=False)
                names.append(name)
                if name in wanted and name not in found:
                    if cls not in _MX_NUMERIC or complex_:
                        found[name] = "complex" if complex_ else _MX_NAMES.get(cls, f"class {cls}")
                    else:
                        need = _mat5_budget(name, dims, budget)
                        budget -= need
                        if inb > need + 4096:  # (the data are at most 8 bytes per element, + the header)
                            raise _Mat5Error(f"{name!r}: declared size {inb} does not match its dimensions {dims}")
                        if 8 + inb > len(body):
                            body += more(8 + inb - len(body))
                        if len(body) < 8 + inb:
                            raise _Mat5Error(f"{name!r}: the compressed data is shorter than its declared size")
                        if len(more(16)) > 8:  # (at most padding after the element)
                            raise _Mat5Error(f"{name!r}: the compressed data inflates beyond its declared size")
                        found[name] = _mat5_matrix(body, 8, 8 + inb, bo)[1]
                pos = nxt
                continue
            if typ == 14:  # miMATRIX, uncompressed
                hdr = f.read(min(n, 4096))
                name, cls, complex_, dims = _mat5_header(tag + hdr, 8, 8 + len(hdr), bo, complete=False)
                names.append(name)
                if name in wanted and name not in found:
                    if cls not in _MX_NUMERIC or complex_:
                        found[name] = "complex" if complex_ else _MX_NAMES.get(cls, f"class {cls}")
                    else:
                        need = _mat5_budget(name, dims, budget)
                        budget -= need
                        if n > need + 4096:
                            raise _Mat5Error(f"{name!r}: declared size {n} does not match its dimensions {dims}")
                        f.seek(pos)
                        body = f.read(8 + n)
                        found[name] = _mat5_matrix(body, 8, 8 + n, bo)[1]
            pos = nxt
    return names, found


def _mat5_tag_sizes(buf: bytes, bo: str) -> tuple[int, int]:
    first, second = (int(v) for v in np.frombuffer(buf, dtype=bo + "u4", count=2, offset=0))
    if first >> 16:
        return first & 0xFFFF, first >> 16
    return first, second


def _mat5_header(buf: Any, start: int, end: int, bo: str, complete: bool = True) -> tuple[str, int, bool, tuple]:
    """(name, class, complex, dims) of the miMATRIX body ``buf[start:end]`` (its first bytes suffice)."""
    typ, n, p, pos = _mat5_tag(buf, start, end, bo)  # array flags
    if typ != 6 or n != 8:
        raise _Mat5Error("bad array flags")
    flags = int(np.frombuffer(buf, dtype=bo + "u4", count=1, offset=p)[0])
    typ, n, p, pos = _mat5_tag(buf, pos, end, bo)  # dimensions
    if typ != 5 or n % 4 or n == 0:
        raise _Mat5Error("bad dimensions")
    dims = tuple(int(d) for d in np.frombuffer(buf, dtype=bo + "i4", count=n // 4, offset=p))
    if any(d < 0 for d in dims):
        raise _Mat5Error("negative dimension")
    typ, n, p, pos = _mat5_tag(buf, pos, end, bo)  # name
    if typ not in (1, 2):
        raise _Mat5Error("bad array name")
    return bytes(buf[p:p + n]).decode("latin1"), flags & 0xFF, bool(flags & 0x0800), dims


def _mat5_budget(name: str, dims: tuple, budget: int) -> int:
    """Bytes (as float64) of a wanted variable of ``dims``; _Mat5Error beyond what is left of the budget."""
    count = 1
    for d in dims:
        count *= d
    need = 8 * count
    if need > budget:
        raise _Mat5Error(f"variable {name!r} ({'x'.join(map(str, dims))}) is larger than a MATLAB v5 log may be "
                         f"here ({MAT5_MAX_BYTES >> 20} MiB of samples in all); save it as v7.3 (HDF5), CSV or .npy")
    return need


def _open_mat(path: str, mapping: Mapping[str, str], block_rows: int,
              required: Sequence[str] = REQUIRED) -> _ArraySource:
    try:
        with open(path, "rb") as f:
            head = f.read(1024)
    except OSError as exc:
        raise LogError(f"{path}: cannot open: {exc.strerror or exc}") from None
    if head[512:520] == b"\x89HDF\r\n\x1a\n" or head[:8] == b"\x89HDF\r\n\x1a\n":
        return _open_mat73(path, mapping, block_rows, required)
    wanted = {mapping.get(c, c) for c in ALL_COLUMNS}
    try:
        found, data = _read_mat5(path, wanted)
    except _Mat5Error as exc:
        raise LogError(f"{path}: not a readable MATLAB .mat file ({exc})") from None
    except (OSError, ValueError, MemoryError) as exc:
        raise LogError(f"{path}: not a readable MATLAB .mat file ({_shorten(str(exc), 80)})") from None
    for name, value in data.items():
        if isinstance(value, str):
            raise LogError(f"{path}: variable {name!r} is not a real numeric vector ({value})")
    idx = _resolve_columns(found, mapping, path, required)
    vecs = {c: _as_vector(data[found[i]], found[i], path) for c, i in idx.items()}
    return _ArraySource(path, "mat-v5", vecs, {c: found[i] for c, i in idx.items()}, block_rows)


def _open_mat73(path: str, mapping: Mapping[str, str], block_rows: int,
                required: Sequence[str] = REQUIRED) -> _ArraySource:
    import h5py

    try:
        h5 = h5py.File(path, "r")
    except Exception as exc:
        raise LogError(f"{path}: not a readable MATLAB v7.3 (HDF5) file ({_shorten(str(exc), 80)})") from None
    try:
        try:
            found = [k for k in h5.keys() if isinstance(h5[k], h5py.Dataset) and not k.startswith("#")]
        except Exception as exc:  # a corrupt HDF5 file
            raise LogError(f"{path}: not a readable MATLAB v7.3 (HDF5) file ({type(exc).__name__})") from None
        idx = _resolve_columns(found, mapping, path, required)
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
            vecs[c] = _H5Vector(ds)
        return _ArraySource(path, "mat-v7.3", vecs, {c: found[i] for c, i in idx.items()}, block_rows,
                            closer=h5.close)
    except LogError:
        h5.close()
        raise
    except Exception as exc:  # whatever else a hostile HDF5 file makes h5py raise: one line naming the file
        h5.close()
        raise LogError(f"{path}: not a readable MATLAB v7.3 (HDF5) log ({type(exc).__name__}: "
                       f"{_shorten(str(exc), 80)})") from None
    except BaseException:
        h5.close()
        raise


class _H5Vector:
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


def _detect_format(path: str) -> str:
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
        raise LogError(f"{path}: cannot open: {exc.strerror or exc}") from None
    if head.startswith(b"\x93NUMPY"):
        return "npy"
    if head.startswith(b"MATLAB") or head[512:520] == b"\x89HDF\r\n\x1a\n":
        return "mat"
    raise LogError(f"{path}: unknown log format {ext or '(no extension)'!r} (expected .csv, .mat or .npy)")


# ------------------------------------------------------------------------------------------ the reader
@_quiet_fp
def _estimate_ts(t: np.ndarray) -> float:
    """Median interval; the mean over the window instead when every interval is near the median."""
    d = np.diff(t)
    med = float(np.median(d))
    if np.all(np.abs(d - med) <= UNIFORMITY_TOLERANCE * med):
        return float((t[-1] - t[0]) / (t.shape[0] - 1))
    return med


class BufferPool:
    """Reusable numpy buffers for a stream of blocks: :meth:`get` returns a free buffer of at least the
    asked rows (its first rows are then the caller's), allocating one only when none is free. A buffer is
    free when nothing else refers to it (no view of it is alive anywhere: numpy views keep their base), so
    a block handed on (a queue, a writer thread, a caller holding a chunk) is never overwritten. Reuse
    matters because the pages of a fresh block of tens of MB cost about as much to fault in as the
    observer takes to fill them."""

    def __init__(self, cols: int, dtype: Any = np.float64, keep: int = 6):
        self.cols = int(cols)
        self.dtype = np.dtype(dtype)
        self.keep = int(keep)
        self._bufs: list[np.ndarray] = []

    def get(self, rows: int, min_rows: int = 0) -> np.ndarray:
        """A C-contiguous (>= rows, cols) buffer (2-D; 1-D of >= rows when cols == 0); a new one has
        max(rows, min_rows) rows."""
        rows = int(rows)
        for i in range(len(self._bufs)):  # (not enumerate: its tuple would hold one more reference)
            b = self._bufs[i]
            # references: the list, b, getrefcount's argument
            if sys.getrefcount(b) <= 3:
                if b.shape[0] >= rows:
                    return b
                del self._bufs[i]  # free but too small: dropped (blocks grow only at the start)
                break
        shape = (max(rows, int(min_rows)),) if self.cols == 0 else (max(rows, int(min_rows)), self.cols)
        b = np.empty(shape, self.dtype)
        if len(self._bufs) < self.keep:
            self._bufs.append(b)
        return b


class LogReader:
    """An open log, streamed in chunks of at most ``chunk_size`` samples; see :func:`open_log`.

    Attributes: ``info`` (:class:`LogInfo`), ``stats`` (:class:`LogStats`, complete after the last chunk),
    ``warnings`` (one-line messages for the CLI to print, complete after the last chunk). Use it as a
    context manager (or call :meth:`close`). :meth:`iter_chunks` (or iterating the reader) may be done once.
    """

    def __init__(self, path: str | os.PathLike[str], columns: str | Mapping[str, str] | None = None,
                 expected_ts: float | None = None, ts_tolerance: float = 1e-3, resample: bool = False,
                 chunk_size: int = 1_000_000, required: Sequence[str] = REQUIRED,
                 _block_bytes: int | None = None):
        self.path = os.fspath(path)
        if int(chunk_size) < 1:
            raise ValueError("chunk_size must be >= 1")
        self.chunk_size = int(chunk_size)
        if expected_ts is not None and not (math.isfinite(expected_ts) and expected_ts > 0):
            raise ValueError(f"expected_ts must be a positive number, got {expected_ts!r}")
        mapping = parse_column_map(columns)
        required = tuple(required)
        if "t" not in required or not set(required) <= set(ALL_COLUMNS):
            raise ValueError(f"required must include 't' and name known columns, got {required!r}")
        self.stats = LogStats()
        self._over_first: dict[str, str] = {}
        self._started = False
        self._closed = False
        self._prev_t: float | None = None
        self._prev_line: int | None = None
        self._raw_rows = 0
        self._resample = False
        self._ts_raw = math.nan
        if os.path.isdir(self.path) and self.path != "-":
            raise LogError(f"{self.path}: is a directory, not a log file")
        if not os.path.exists(self.path) and self.path != "-":
            raise LogError(f"{self.path}: cannot open: no such file")
        fmt = _detect_format(self.path)
        if fmt == "csv":
            bb = _block_bytes or max(1 << 16, min(self.chunk_size * 48, 1 << 26))
            src: Any = _CsvSource(self.path, mapping, bb, None if _block_bytes else self.chunk_size, required)
        elif fmt == "npy":
            src = _open_npy(self.path, mapping, _block_bytes or max(self.chunk_size, 1 << 16), required)
        else:
            src = _open_mat(self.path, mapping, _block_bytes or max(self.chunk_size, 1 << 16), required)
        self._src = src
        self._blocks = src.blocks()
        try:
            self._open(expected_ts, ts_tolerance, resample)
        except BaseException:
            self.close()
            raise

    @_quiet_fp
    def _open(self, expected_ts: float | None, ts_tolerance: float, resample: bool) -> None:
        src = self._src
        head, pending = self._read_window()
        t = np.concatenate([r.t for r in head])[: TS_WINDOW + 1]
        ts_raw = _estimate_ts(t)
        self._ts_raw = ts_raw
        ts = ts_raw
        if expected_ts is not None:
            if abs(ts_raw - expected_ts) > ts_tolerance * expected_ts and not resample:
                raise LogError(
                    f"{self.path}: sample time {ts_raw:.9g} s of the log differs from the expected "
                    f"{expected_ts:.9g} s by {abs(ts_raw / expected_ts - 1) * 100:.3g} % "
                    f"(more than {ts_tolerance * 100:.3g} %); resample to use it anyway"
                )
        if resample:
            self._resample = True
            ts = float(expected_ts) if expected_ts is not None else ts_raw
        if isinstance(src, _CsvSource):
            n_exact = None
            rows, used = src.rows_parsed, src.bytes_parsed
            if src.eof and src.lo == src.n and pending is None:
                est = rows
            elif src.size and rows:
                est = rows + int(max(0, src.size - src.header_end - used) / (used / rows))
            else:
                est = rows
        else:
            n_exact = est = src.n
        self._t0 = float(t[0])
        self.info = LogInfo(
            path=self.path, format=src.format, n_samples=n_exact, n_samples_estimate=int(est),
            sample_time=ts, raw_sample_time=ts_raw, t_start=self._t0, has_force=src.has_force,
            columns=dict(src.columns), resampled=self._resample,
        )
        # check the window now, so that errors near the start surface at open time
        self._head = [self._check(r) for r in head]
        if pending is not None:
            raise pending

    # ---- reading and checking
    def _read_window(self) -> tuple[list[_Raw], LogError | None]:
        """Raw blocks until TS_WINDOW + 1 samples (or the end, or an error) for the sample-time estimate.

        The window stops before the first error that does not depend on Ts (bad row, non-finite or
        non-increasing t), so that the estimate, and hence every later check, does not depend on how the
        file is cut into blocks.
        """
        head: list[_Raw] = []
        count = 0
        pending = None
        while count < TS_WINDOW + 1:
            try:
                raw = next(self._blocks)
            except StopIteration:
                break
            except _Pending as p:
                pending = p.error
                if p.raw is not None and len(p.raw):
                    head.append(p.raw)
                break
            head.append(raw)
            count += len(raw)
        prev_t, prev_line = None, None
        for b, raw in enumerate(head):
            err = self._time_error(raw, prev_t, prev_line, None, sum(len(r) for r in head[:b]))
            if err is not None:
                head = head[:b] + [raw.head(err[0])]
                pending = err[1]
                break
            prev_t, prev_line = float(raw.t[-1]), None if raw.lines is None else int(raw.lines[-1])
        head = [r for r in head if len(r)]
        n = sum(len(r) for r in head)
        if n < 2:
            if pending is not None:
                raise pending
            raise LogError(f"{self.path}: only {n} sample; at least 2 are needed to find the sample time")
        return head, pending

    def _where(self, raw: _Raw, i: int, base_row: int) -> str:
        if raw.lines is not None:
            return f"line {int(raw.lines[i])}"
        return f"sample {base_row + i + 1}"

    @_quiet_fp
    def _time_error(self, raw: _Raw, prev_t: float | None, prev_line: int | None,
                    ts: float | None, base: int) -> tuple[int, LogError] | None:
        """The first time error in ``raw`` (index, error), given the previous sample's time."""
        t = raw.t
        n = t.shape[0]
        if n == 0:
            return None
        off = 0 if prev_t is None else 1  # d[k] is the interval ending at sample k + 1 - off
        check_uniform = ts is not None and not self._resample
        # quick test from the extreme intervals: a non-finite t makes some interval NaN or +-inf
        if n - 1 + off == 0:
            if math.isfinite(t[0]):
                return None
        else:
            dmin, dmax = _interval_range(raw, prev_t)
            if dmin > 0 and math.isfinite(dmax) and (
                    not check_uniform or (dmax - ts <= UNIFORMITY_TOLERANCE * ts  # type: ignore[operator]
                                          and ts - dmin <= UNIFORMITY_TOLERANCE * ts)):  # type: ignore[operator]
                return None
        if prev_t is None:
            d = np.subtract(t[1:], t[:-1])
        else:
            d = np.empty(n)
            d[0] = t[0] - prev_t
            np.subtract(t[1:], t[:-1], out=d[1:])
        cands = []
        bad = ~np.isfinite(t)
        if bad.any():
            cands.append((int(np.argmax(bad)), "t"))
        with np.errstate(invalid="ignore"):
            nonincr = d <= 0
            if nonincr.any():
                cands.append((int(np.argmax(nonincr)) + 1 - off, "order"))
            if check_uniform:
                dev = np.abs(d - ts) > UNIFORMITY_TOLERANCE * ts  # type: ignore[operator]
                if dev.any():
                    cands.append((int(np.argmax(dev)) + 1 - off, "uniform"))
        if not cands:  # pragma: no cover - the quick test and the detailed one agree
            return None
        i, kind = min(cands)
        where = self._where(raw, i, base)
        name = self._src.columns.get("t", "t")
        if kind == "t":
            return i, LogError(f"{self.path}: {where}, column {name}: time is not finite ({float(t[i])!r})")
        before = float(t[i - 1]) if i > 0 else float(prev_t)  # type: ignore[arg-type]
        if i > 0:
            pwhere = self._where(raw, i - 1, base)
        else:
            pwhere = f"line {prev_line}" if prev_line is not None else f"sample {base}"
        if kind == "order":
            verb = "repeats" if float(t[i]) == before else "goes backwards"
            return i, LogError(
                f"{self.path}: {where}, column {name}: time {verb} "
                f"(t = {float(t[i])!r} s after {before!r} s on {pwhere})"
            )
        return i, LogError(
            f"{self.path}: {where}, column {name}: sample interval {float(t[i]) - before:.6g} s "
            f"(since {pwhere}) is not the sample time {ts:.6g} s (a gap or jitter; resample to repair it)"
        )

    def _check(self, raw: _Raw) -> _Raw:
        """All checks of one raw block in file order, and the counts; raises on an error."""
        err = self._time_error(raw, self._prev_t, self._prev_line, self._ts_raw, self._raw_rows)
        if err is not None:
            self._count(raw.head(err[0]))
            raise err[1]
        self._count(raw)
        self._raw_rows += len(raw)
        self._prev_t = float(raw.t[-1])
        self._prev_line = None if raw.lines is None else int(raw.lines[-1])
        return raw

    @_quiet_fp
    def _count(self, raw: _Raw) -> None:
        """Non-finite values per column and voltages beyond the limit (in the file's samples)."""
        if not len(raw):
            return
        st = self.stats
        raw.all_valid = True
        summ = _summary(raw)
        for arr, names, finite in ((raw.U, ("Uy", "Uz"), summ[2]), (raw.delta, ("y", "z"), summ[3]),
                                   (raw.F, ("Fy", "Fz"), summ[4])):
            if arr is None or finite:
                continue
            if names[0] != "Fy":
                raw.all_valid = False
            fin = np.isfinite(arr)
            for j, canon in enumerate(names):
                if canon in self._src.columns:
                    k = int(arr.shape[0] - np.count_nonzero(fin[:, j]))
                    if k:
                        st.non_finite[canon] = st.non_finite.get(canon, 0) + k
        U = raw.U
        umin, umax = summ[5], summ[6]
        if umax <= VOLTAGE_LIMIT and umin >= -VOLTAGE_LIMIT:
            return
        for j, canon in enumerate(("Uy", "Uz")):
            col = U[:, j]
            with np.errstate(invalid="ignore"):
                over = np.abs(col) > VOLTAGE_LIMIT
            k = int(np.count_nonzero(over))
            if k:
                if canon not in st.over_voltage:
                    self._over_first[canon] = self._where(raw, int(np.argmax(over)), self._raw_rows)
                st.over_voltage[canon] = st.over_voltage.get(canon, 0) + k
                st.max_abs_voltage[canon] = max(st.max_abs_voltage.get(canon, 0.0),
                                                float(np.max(np.abs(col[over]))))

    @property
    def warnings(self) -> list[str]:
        """One-line warnings (voltages beyond +-10 V) for the samples read so far."""
        out = []
        for canon in ("Uy", "Uz"):
            k = self.stats.over_voltage.get(canon)
            if k:
                name = self._src.columns.get(canon, canon)
                out.append(
                    f"{self.path}: column {name}: {k} sample(s) beyond +-{VOLTAGE_LIMIT:g} V, the first on "
                    f"{self._over_first[canon]} (max |{name}| = {self.stats.max_abs_voltage[canon]:.6g} V)"
                )
        return out

    def _raw_stream(self) -> Iterator[_Raw]:
        head, self._head = self._head, []
        yield from head
        while True:
            try:
                raw = next(self._blocks)
            except StopIteration:
                return
            except _Pending as p:
                if p.raw is not None and len(p.raw):
                    yield self._check(p.raw)
                raise p.error from None
            yield self._check(raw)

    def _resampled(self, raws: Iterator[_Raw]) -> Iterator[_Raw]:
        """Linear interpolation onto t0 + k * ts, streaming (one raw sample carried between blocks)."""
        ts = self.info.sample_time
        gap = _GAP_FACTOR * self._ts_raw
        k_next = 0
        carry: _Raw | None = None
        for raw in raws:
            blk = raw if carry is None else _Raw.concat([carry, raw])
            t = blk.t
            k_stop = int(math.floor((t[-1] - self._t0) / ts * (1 + 1e-12))) + 1
            if k_stop > k_next:
                tg = self._t0 + np.arange(k_next, k_stop) * ts
                pos = np.clip(np.searchsorted(t, tg, side="right") - 1, 0, len(t) - 1)
                nxt = np.minimum(pos + 1, len(t) - 1)
                span = t[nxt] - t[pos]
                w = np.zeros_like(tg)
                inside = span > 0
                with np.errstate(all="ignore"):
                    w[inside] = np.clip((tg[inside] - t[pos][inside]) / span[inside], 0.0, 1.0)
                hole = (span > gap) & (w > 0)

                def interp(a: np.ndarray) -> np.ndarray:
                    out = a[pos] + (a[nxt] - a[pos]) * w[:, None]
                    exact = w == 0
                    out[exact] = a[pos][exact]  # a grid point on a sample copies it (also next to NaN)
                    out[hole] = np.nan
                    return out

                with np.errstate(all="ignore"):
                    out = _Raw(tg, interp(blk.U), interp(blk.delta), None if blk.F is None else interp(blk.F), None)
                yield out
                k_next = k_stop
            carry = blk.part(len(blk) - 1, len(blk))
            carry.lines = None

    def iter_chunks(self) -> Iterator[LogChunk]:
        """Yield consecutive :class:`LogChunk` of at most ``chunk_size`` samples each.

        The sizes may vary (a chunk never spans two of the reader's blocks, which saves a copy); CSV
        blocks adapt to hold about ``chunk_size`` rows.
        """
        if self._started:
            raise RuntimeError("LogReader.iter_chunks() can be called only once")
        self._started = True
        cs = self.chunk_size
        stream: Iterator[_Raw] = self._raw_stream()
        if self._resample:
            stream = self._resampled(stream)
        try:
            for raw in stream:
                for start in range(0, len(raw), cs):
                    yield self._emit(raw.part(start, start + cs) if len(raw) > cs else raw)
            self.info.n_samples = self.stats.n_samples
            for w in self.warnings:
                _LOG.warning("%s", w)
        finally:
            self.close()

    @_quiet_fp
    def _emit(self, raw: _Raw) -> LogChunk:
        st = self.stats
        n = len(raw)
        ch = LogChunk(t=raw.t, U=raw.U, delta=raw.delta, F=raw.F, first_row=st.n_samples, lines=raw.lines)
        if not raw.all_valid and not all(_summary(raw)[2:4]):
            st.n_invalid += int(n - np.count_nonzero(ch.valid))
        st.n_samples += n
        st.duration = float(raw.t[-1] - self._t0)
        return ch

    def __iter__(self) -> Iterator[LogChunk]:
        return self.iter_chunks()

    def read_all(self) -> LogChunk:
        """The whole log as one chunk (first_row 0)."""
        chunks = list(self.iter_chunks())
        raw = _Raw.concat([_Raw(c.t, c.U, c.delta, c.F, c.lines) for c in chunks])
        # own contiguous arrays (a single chunk may be column views of a reader's larger block buffer)
        own = [None if a is None else np.ascontiguousarray(a) for a in (raw.t, raw.U, raw.delta, raw.F)]
        return LogChunk(t=own[0], U=own[1], delta=own[2], F=own[3], first_row=0, lines=raw.lines)

    def close(self) -> None:
        """Release the file (idempotent; done automatically at the end of iter_chunks)."""
        if self._closed:
            return
        self._closed = True
        blocks = getattr(self, "_blocks", None)
        if blocks is not None:
            try:
                blocks.close()
            except ValueError:  # still running in a reader thread left blocked after an interruption
                pass
        src = getattr(self, "_src", None)
        if src is not None:
            if isinstance(src, _CsvSource):
                src.f.close()
            else:
                src.close()

    def __enter__(self) -> "LogReader":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def open_log(path: str | os.PathLike[str], columns: str | Mapping[str, str] | None = None,
             expected_ts: float | None = None, ts_tolerance: float = 1e-3, resample: bool = False,
             chunk_size: int = 1_000_000, required: Sequence[str] = REQUIRED) -> LogReader:
    """Open a log (CSV, .mat v5/v7.3, .npy by extension) for streaming; see the module documentation.

    required: the columns that must exist (default t, Uy, Uz, y, z); a missing non-required one reads as
    NaN (e.g. ``required=("t", "Uy", "Uz")`` for the input of ``simulate``, which has no y, z).
    columns: mapping canonical -> file name, as a dict or ``"y=disp_y,Uy=V1"``. expected_ts: the
    observer's sample time (s); a log whose Ts differs by more than ts_tolerance (relative) is refused with
    a LogError, unless resample=True (then it is resampled onto the expected grid). The header, the column
    names, the sample time and the first ~10^4 samples are checked here, so most bad files fail at open;
    later errors are raised by iter_chunks. Raises LogError on bad input, ValueError on bad arguments.
    """
    return LogReader(path, columns=columns, expected_ts=expected_ts, ts_tolerance=ts_tolerance,
                     resample=resample, chunk_size=chunk_size, required=required)


def read_log(path: str | os.PathLike[str], **kw: Any) -> LogChunk:
    """The whole log as one :class:`LogChunk` (keywords as for :func:`open_log`)."""
    with open_log(path, **kw) as reader:
        return reader.read_all()


# ------------------------------------------------------------------------------------------ writing
class AtomicWriter(_AtomicWriter):
    """:class:`piezo_uio.files.atomic.AtomicWriter` raising :class:`LogError`: a temporary file in the same
    directory, renamed over ``path`` when the block ends normally, deleted when it raises. ``mode`` "w"
    (text, newline "\\n") or "wb". Yields the open file object."""

    def __init__(self, path: str | os.PathLike[str], mode: str = "w"):
        super().__init__(path, mode, error=LogError)


@_quiet_fp
def round_significant(x: np.ndarray, digits: int) -> np.ndarray:
    """``x`` rounded to ``digits`` (1..15) significant digits, as the nearest float64 of that decimal.

    The shortest text that reads back to the result is then at most ``digits`` digits long when
    10**(digits - 22) <= |x| < 1e22 (``m / 10**s`` with m an integer and 10**s exact is correctly rounded);
    outside that range the value is as close but its text may be longer.
    Non-finite values and zeros are returned unchanged.
    """
    x = np.asarray(x, dtype=np.float64)
    ax = np.abs(x)
    ok = np.isfinite(x) & (ax > 0)
    e = np.floor(np.log10(np.where(ok, ax, 1.0))).astype(np.int64)
    s = (int(digits) - 1) - e  # decimal places to keep
    big = np.abs(s) >= _POW10.shape[0]  # subnormal-range values: left as they are
    sc = _POW10[np.where(big, 0, np.abs(s))]
    out = np.where(s >= 0, np.rint(x * sc) / sc, np.rint(x / sc) * sc)
    return np.where(ok & ~big & np.isfinite(out), out, x)


_POW10 = np.array([float(f"1e{k}") for k in range(309)])  # exact up to 1e22, correctly rounded beyond


def _arrow_csv(table: Any) -> bytes:
    import pyarrow.csv as pacsv

    buf = io.BytesIO()
    pacsv.write_csv(table, buf, pacsv.WriteOptions(include_header=False, quoting_style="none"))
    return buf.getvalue()


def format_csv_block(columns: Sequence[np.ndarray], digits: Sequence[int | None] | int | None = 9,
                     int_columns: Sequence[np.ndarray] = (), threads: int = 2) -> bytes:
    """Format rows as CSV bytes, vectorised (pyarrow's writer, no Python loop over rows).

    columns: float arrays, each (n,) or (n, m) (a 2-D array gives m CSV columns); digits: significant
    digits (1..15) per entry of ``columns`` (or one for all): values are rounded with
    :func:`round_significant` and written in their shortest form (``0.000125730221``, ``-1.5``, ``1e+22``,
    ``nan``, ``inf``); None writes the exact float64 (shortest round-trip text). int_columns: (n,) integer
    arrays (e.g. the 0/1 valid flag) appended last. ``threads`` > 1 formats parts of the block in
    parallel (pyarrow releases the GIL). Returns n lines, each ending with ``\\n``.
    """
    import pyarrow as pa

    cols = [np.asarray(c, dtype=np.float64).reshape(len(c), -1) for c in columns]
    n = cols[0].shape[0] if cols else len(int_columns[0])
    if digits is None or isinstance(digits, int):
        digits = [digits] * len(cols)
    arrays: list[np.ndarray] = []
    for c, d in zip(cols, digits):
        if d is not None and not 1 <= int(d) <= 15:
            raise ValueError(f"digits must be 1..15 or None (exact), got {d}")
        ct = np.ascontiguousarray(c.T)  # one contiguous row per CSV column (zero-copy into arrow)
        r = ct if d is None else round_significant(ct, int(d))
        arrays.extend(r[j] for j in range(r.shape[0]))
    arrays.extend(np.asarray(ic).reshape(n).astype(np.int64) for ic in int_columns)
    if not arrays:
        return b"\n" * n
    names = [f"c{j}" for j in range(len(arrays))]
    if threads <= 1 or n < 20_000:
        return _arrow_csv(pa.table(dict(zip(names, arrays))))
    from concurrent.futures import ThreadPoolExecutor

    step = -(-n // threads)
    tables = [pa.table({nm: a[s:s + step] for nm, a in zip(names, arrays)}) for s in range(0, n, step)]
    with ThreadPoolExecutor(max_workers=threads) as pool:
        return b"".join(pool.map(_arrow_csv, tables))


def estimate_header(n_states: int) -> list[str]:
    """Column names of the estimate output: t, Fy_hat, Fz_hat, y_hat, z_hat, x1..xn, valid."""
    return list(ESTIMATE_COLUMNS) + [f"x{i}" for i in range(1, int(n_states) + 1)] + ["valid"]


def _sync_file_range() -> Any:
    """libc's sync_file_range (Linux), or None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        fn = ctypes.CDLL(None, use_errno=True).sync_file_range
    except (OSError, AttributeError):  # pragma: no cover - not glibc / musl
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_longlong, ctypes.c_longlong, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


class _WriteBehind:
    """Write-behind for long outputs (Linux): once ``START`` bytes are written, each further ``STEP`` is
    handed to the disk as it is written, and what lies more than ``KEEP`` bytes behind the write
    position is waited for and dropped from the page cache. A 10 GB estimate then neither fills the page
    cache (evicting the user's files) nor needs fresh page-cache pages for all of it: the same pages are
    reused. On the development VM, whose fresh pages are slow to fault in, this took npy -> npy with the
    state columns from 2.5 to 5.5 M samples/s in tools/bench_logs.py. Does nothing elsewhere or for short
    outputs."""

    START = 16 << 20
    STEP = 8 << 20
    KEEP = 32 << 20
    _WRITE, _WAIT = 2, 1 | 2 | 4  # SYNC_FILE_RANGE_WRITE; WAIT_BEFORE | WRITE | WAIT_AFTER

    def __init__(self, f: Any, path: str):
        self.f = f
        self.path = path
        self.sfr = _sync_file_range()
        try:
            self.fd = f.fileno() if self.sfr is not None and hasattr(os, "posix_fadvise") else -1
        except (OSError, ValueError, AttributeError):  # pragma: no cover - not a real file
            self.fd = -1
        self.started = 0  # bytes handed to writeback
        self.dropped = 0  # bytes waited for and dropped from the cache

    def _call(self, start: int, length: int, flags: int) -> None:
        if self.sfr(self.fd, start, length, flags) != 0:
            import ctypes

            err = ctypes.get_errno()
            raise LogError(f"{self.path}: cannot write: {os.strerror(err)}")

    def write(self, data: Any) -> None:
        self.f.write(data)
        self.after_write()

    def finish(self) -> None:
        pass

    def abort(self) -> None:
        pass

    def after_write(self, pos: int | None = None) -> None:
        """After a write through ``f`` (pos None), or an ``os.pwrite`` on its descriptor ending at ``pos``
        (the output written in order)."""
        if self.fd < 0:
            return
        if pos is None:
            pos = self.f.tell()
        if pos < self.START or pos - self.started < self.STEP:
            return
        self.f.flush()
        self._call(self.started, pos - self.started, self._WRITE)
        self.started = pos
        drop_to = (pos - self.KEEP) // mmap.PAGESIZE * mmap.PAGESIZE
        if drop_to > self.dropped:
            self._call(self.dropped, drop_to - self.dropped, self._WAIT)
            os.posix_fadvise(self.fd, self.dropped, drop_to - self.dropped, os.POSIX_FADV_DONTNEED)
            self.dropped = drop_to


def _direct_io() -> bool:
    """Uncached (O_DIRECT) writing can be tried here: Linux, with os.pwrite and fcntl."""
    return sys.platform.startswith("linux") and hasattr(os, "O_DIRECT") and hasattr(os, "pwrite")


class _DirectWriter:
    """Uncached writing for long outputs (Linux O_DIRECT), with the writes to the disk in threads of their own.

    The output goes into one of ``BUFFERS`` page-aligned staging buffers of ``BUFFER`` bytes: copied in by
    ``write``, or formatted straight into it by ``write_formatted`` (CSV text, no copy). A buffer that is
    full (or too full for the next block) is handed to the I/O threads up to its last whole ``ALIGN``
    block, the rest carried to the start of the next buffer; they write it with ``pwrite`` on the file
    switched to direct I/O (on the first hand-over) while the next one is filled. The output then never
    goes through the page cache: a 10 GB estimate does not evict the user's files, costs no page-cache copy
    or writeback, and needs no fresh page-cache pages (slow to fault in on a VM whose memory the host backs
    lazily; ``tools/bench_logs.py`` prints each way of writing's GB/s and CPU s per GB). At ``finish`` the
    last buffer is written direct up to its last whole block, the rest through the page cache; an output
    shorter than one buffer is one ordinary write. Where the file system refuses direct I/O (at the fcntl,
    or a write failing with EINVAL) the same writes go through the page cache, with the write-behind of
    :class:`_WriteBehind`.

    ``write`` raises the first failure of the I/O threads as a LogError naming the file; ``finish`` writes
    the rest and waits; ``abort`` drops what is pending. Not thread-safe: one writer thread calls it.
    """

    BUFFER = 4 << 20  # bytes per staging buffer: a multiple of ALIGN
    BUFFERS = 3  # one being filled, up to two being written
    IO_THREADS = 2  # two writes in flight: more bandwidth than one on the development VM's virtual disk
    ALIGN = 4096  # direct I/O alignment of addresses, sizes and offsets (a multiple of any block size)

    def __init__(self, f: Any, path: str):
        import queue
        import threading

        f.flush()
        self.f = f
        self.path = path
        self.fd = f.fileno()
        self.direct = False  # O_DIRECT is set on fd
        self._tried = False  # setting it was tried
        self.offset = 0  # file offset of the buffer being filled
        self.fill = 0  # bytes in it
        self.written = 0  # bytes the I/O thread has written
        self.direct_bytes = 0  # of which with direct I/O
        self._error: BaseException | None = None
        self._behind = _WriteBehind(f, path)  # for writes through the page cache (direct I/O refused)
        self._cancel = False
        self._all: list[tuple[mmap.mmap, memoryview]] = []
        self._free: "queue.Queue" = queue.Queue()
        self._todo: "queue.Queue" = queue.Queue()
        self._cur: tuple[mmap.mmap, memoryview] | None = None
        self._threads = [threading.Thread(target=self._run, name=f"piezo_uio-io{i}", daemon=True)
                         for i in range(self.IO_THREADS)]
        self._count_lock = threading.Lock()
        self._behind_lock = threading.Lock()
        self._direct_lock = threading.Lock()
        self._started = False
        self._room = 0  # bytes of the last reserve()'s room not committed yet

    # -- the writer thread ------------------------------------------------------------------------------
    def write(self, data: Any) -> None:
        self._raise()
        with memoryview(data) as whole:
            mv = whole if whole.ndim == 1 and whole.format == "B" else whole.cast("B")
            try:
                n, pos = len(mv), 0
                while pos < n:
                    if self._cur is None:
                        self._cur = self._buffer()
                    k = min(n - pos, self.BUFFER - self.fill)
                    self._cur[1][self.fill:self.fill + k] = mv[pos:pos + k]
                    self.fill += k
                    pos += k
                    if self.fill == self.BUFFER:
                        self._submit()
            finally:
                if mv is not whole:
                    mv.release()

    def _buffer(self) -> tuple[mmap.mmap, memoryview]:
        import queue

        try:
            return self._free.get_nowait()
        except queue.Empty:
            pass
        if len(self._all) < self.BUFFERS:
            mm = mmap.mmap(-1, self.BUFFER)  # anonymous: page-aligned
            buf = (mm, memoryview(mm))
            self._all.append(buf)
            return buf
        buf = self._free.get()  # all in flight: wait for one
        self._raise()
        return buf

    def write_formatted(self, fmt: Any, rows: np.ndarray, row_max: int, extra: int) -> None:
        """Format ``rows`` straight into the staging buffers (no copy): ``fmt(block, out)`` writes the text
        of ``block`` at the start of ``out``, a writeable buffer of at least ``len(block) * row_max + extra``
        bytes, and returns its parts [(0, length)]."""
        self._raise()
        i, n = 0, rows.shape[0]
        while i < n:
            m = self._fit(row_max, n - i, extra)
            if m < 1:
                raise ValueError(f"write_formatted: a row needs up to {row_max + extra} bytes, more than "
                                 f"a staging buffer ({self.BUFFER} B) holds")
            with self._cur[1][self.fill:] as out:
                parts = fmt(rows[i:i + m], out)
            if len(parts) != 1 or parts[0][0] != 0:
                raise RuntimeError("write_formatted: fmt must return [(0, length)]")
            self.fill += parts[0][1]
            i += m

    def reserve(self, unit: int, want: int) -> tuple[memoryview, int]:
        """Room in the buffer being filled for up to ``want`` items of ``unit`` bytes, to be written there in
        place (no copy) and then handed on with :meth:`commit`: (a writeable view of the room, how many
        items it holds, at least 1 and at most ``want``). Nothing is written until the commit; a reservation
        that is not committed is dropped by the next one. The view must be let go before :meth:`finish`."""
        self._raise()
        unit, want = int(unit), int(want)
        if not 0 < unit <= self.BUFFER - self.ALIGN or want < 1:
            raise ValueError(f"reserve: unit {unit} B (at most {self.BUFFER - self.ALIGN}) and want {want} (>= 1)")
        m = self._fit(unit, want)
        self._room = m * unit
        return self._cur[1][self.fill:self.fill + self._room], m

    def _fit(self, unit: int, want: int, extra: int = 0) -> int:
        """How many of ``want`` items of up to ``unit`` bytes (plus ``extra`` once) fit in the buffer being
        filled, at most ``want``; a buffer with little room left (fewer than 256 items) is handed on first."""
        if self._cur is None:
            self._cur = self._buffer()
        m = min(want, (self.BUFFER - self.fill - extra) // unit)
        if m < min(want, 256) and self.fill >= self.ALIGN:  # little room left: hand the buffer on
            self._submit()
            if self._cur is None:
                self._cur = self._buffer()
            m = min(want, (self.BUFFER - self.fill - extra) // unit)
        return m

    def commit(self, nbytes: int) -> None:
        """The first ``nbytes`` of the last :meth:`reserve`'s room are written: they are part of the output."""
        nbytes = int(nbytes)
        if self._cur is None or not 0 <= nbytes <= self._room:
            raise ValueError(f"commit: {nbytes} B, but the room reserved is {self._room} B")
        self._room = 0
        self.fill += nbytes
        if self.fill == self.BUFFER:
            self._submit()

    def _submit(self) -> None:
        """Hand the buffer being filled to the I/O thread, up to its last whole ALIGN block; the rest (a
        partly filled buffer) is carried to the start of the next one."""
        if not self._tried:
            self._tried = True
            self._set_direct(True)
        if not self._started:
            self._started = True
            for t in self._threads:
                t.start()
        whole = self.fill // self.ALIGN * self.ALIGN
        tail = self.fill - whole
        cur, nxt = self._cur, None
        if tail:
            nxt = self._buffer()
            nxt[1][:tail] = cur[1][whole:self.fill]
        self._todo.put((cur, self.offset, whole))
        self.offset += whole
        self._cur, self.fill = nxt, tail

    def _raise(self) -> None:
        exc = self._error
        if exc is None:
            return
        if isinstance(exc, LogError):
            raise exc
        if isinstance(exc, OSError):
            raise LogError(f"{self.path}: cannot write: {exc.strerror or exc}")
        raise LogError(f"{self.path}: cannot write: {type(exc).__name__}: {exc}")

    def _stop_thread(self) -> None:
        if self._started:
            for _ in self._threads:
                self._todo.put(None)
            for t in self._threads:
                t.join()
            self._started = False

    def finish(self) -> None:
        """Write what is left, wait for the I/O thread, leave the file in ordinary (cached) mode."""
        self._stop_thread()
        self._raise()
        try:
            if self.fill:
                n = self.fill
                whole = n // self.ALIGN * self.ALIGN if self.direct else 0
                if whole:
                    self._pwrite(self._cur[1], self.offset, whole)
                self._set_direct(False)
                self._pwrite(self._cur[1], self.offset, n, whole)
                self.offset += n
                self.fill = 0
            self._set_direct(False)
        except (OSError, LogError) as exc:
            self._error = exc
        self._release()
        self._raise()

    def abort(self) -> None:
        """Drop what is pending (the output is being discarded)."""
        self._cancel = True
        self._stop_thread()
        try:
            self._set_direct(False)
        except OSError:
            pass
        self._release()

    def _release(self) -> None:
        for mm, mv in self._all:
            try:
                mv.release()
                mm.close()
            except BufferError:  # a view of a reserved room is still alive (an exception on the way): the
                pass  # mapping is unmapped when the last view of it goes
        self._all = []
        self._cur = None

    # -- the I/O thread ---------------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            item = self._todo.get()
            if item is None:
                return
            buf, offset, n = item
            try:
                if self._error is None and not self._cancel:
                    self._pwrite(buf[1], offset, n)
            except BaseException as exc:  # kept for the writer thread; the buffer goes back either way
                self._error = exc
            finally:
                self._free.put(buf)

    def _set_direct(self, on: bool) -> None:
        import fcntl

        with self._direct_lock:  # the two I/O threads may both turn it off
            if on == self.direct:
                return
            flags = fcntl.fcntl(self.fd, fcntl.F_GETFL)
            if not on:  # first, so that a write of the other I/O thread ending after the switch counts as cached
                self.direct = False
            try:
                fcntl.fcntl(self.fd, fcntl.F_SETFL, (flags | os.O_DIRECT) if on else (flags & ~os.O_DIRECT))
            except OSError:
                if not on:
                    self.direct = True  # (still set: as it is)
                    raise
                return  # not supported by this file system: stay cached
            self.direct = on

    def _fd_direct(self) -> bool:
        """O_DIRECT is set on the file (whatever self.direct says while the other thread switches it)."""
        import fcntl

        with self._direct_lock:
            return bool(fcntl.fcntl(self.fd, fcntl.F_GETFL) & os.O_DIRECT)

    def _pwrite(self, mv: memoryview, offset: int, n: int, start: int = 0) -> None:
        """Write mv[start:n] at offset + start, whole."""
        done = start
        while done < n:
            direct = self.direct
            try:
                with mv[done:n] as part:
                    k = os.pwrite(self.fd, part, offset + done)
            except OSError as exc:
                if exc.errno == errno.EINVAL and (direct or self._fd_direct()):  # refused for direct I/O:
                    self._set_direct(False)  # through the cache (the other I/O thread may be switching it)
                    continue
                raise
            if k <= 0:
                raise OSError(errno.EIO, "write returned no progress")
            done += k
            if direct and not self.direct:  # the other I/O thread turned direct I/O off meanwhile (EINVAL):
                direct = False  # this write may have gone either way; it is counted as cached
            with self._count_lock:
                self.written += k
                if direct:
                    self.direct_bytes += k
            if direct:
                if (offset + done) % self.ALIGN:  # a short write off the block grid: the rest cached
                    self._set_direct(False)
            elif self.direct_bytes == 0:  # direct I/O refused from the start: the page cache, written behind
                with self._behind_lock:  # one I/O thread at a time hands ranges to the disk
                    self._behind.after_write(offset + done)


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
        self.n_states = int(n_states)
        self.digits = int(digits)
        self.t_digits = int(t_digits)
        self.comments = list(comments)
        self.columns = estimate_header(self.n_states)
        self.binary = self.path.lower().endswith(".npy")
        self.rows = 0
        self._atomic = AtomicWriter(self.path, "wb")
        self._f: IO[bytes] | None = None
        self._text = bytearray()  # the compiled formatter's output buffer (write_rows)

    def __enter__(self) -> "EstimateWriter":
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
                self._out = _DirectWriter(self._f, self.path) if _direct_io() else _WriteBehind(self._f, self.path)
            if self.binary:
                self._out.write(b"\0" * 128)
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
        return self.binary and isinstance(getattr(self, "_out", None), _DirectWriter) and sys.byteorder == "little"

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
            if isinstance(self._out, _DirectWriter):
                # into the staging buffers directly, one formatting thread (no copy of the text)
                k = rows.shape[1]
                one = _core.estimate_rows_capacity(1, k, 1)
                row_max = _core.estimate_rows_capacity(2, k, 1) - one
                t_digits, digits = self.t_digits, self.digits
                self._out.write_formatted(lambda b, o: _core.format_estimate_rows(b, t_digits, digits, 1, o),
                                          rows, row_max, one - row_max)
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
        if exc[0] is None:
            try:
                self._out.finish()
                if self.binary:
                    try:
                        _npy_header(self._f, self.rows, len(self.columns))
                    except OSError as e:
                        raise LogError(f"{self.path}: cannot write: {e.strerror or e}") from None
            except BaseException:
                self._atomic.__exit__(*sys.exc_info())
                raise
        else:
            self._out.abort()
        self._atomic.__exit__(*exc)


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
            raise LogError(f"{self.path}: cannot write: {exc.strerror or exc}") from None

    def finish(self) -> None:
        try:
            self.f.flush()
        except OSError as exc:
            raise LogError(f"{self.path}: cannot write: {exc.strerror or exc}") from None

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


def _npy_header(f: IO[bytes], n: int, k: int) -> None:
    """Write the .npy (version 1.0) header of an (n, k) float64 C-order array into the 128-byte slot."""
    head = repr({"descr": "<f8", "fortran_order": False, "shape": (n, k)})
    head = head.ljust(128 - 10 - 1) + "\n"
    f.seek(0)
    f.write(b"\x93NUMPY\x01\x00" + len(head).to_bytes(2, "little") + head.encode("latin1"))


def write_csv_atomic(path: str | os.PathLike[str], header: Sequence[str],
                     chunks: Iterable[np.ndarray], digits: int | None = None,
                     comments: Sequence[str] = ()) -> int:
    """Write (n, k) float blocks as CSV under ``header`` atomically; returns the number of rows.

    digits=None writes the shortest text that reads back to the same float64 (pyarrow's writer, exact);
    an int uses the vectorised :func:`format_csv_block` with that many significant digits (faster, smaller).
    A failure while iterating ``chunks`` (any exception) leaves no file.
    """
    rows = 0
    with AtomicWriter(path, "wb") as f:
        f.write(("".join(f"# {c}\n" for c in comments) + ",".join(header) + "\n").encode("utf-8"))
        for block in chunks:
            block = np.asarray(block, dtype=np.float64)
            block = block.reshape(block.shape[0], -1)
            if block.shape[1] != len(header):
                raise ValueError(f"block has {block.shape[1]} columns, header {len(header)}")
            for s in range(0, block.shape[0], 65536):
                part = block[s:s + 65536]
                f.write(format_csv_block([part], digits))
            rows += block.shape[0]
    return rows


def _log_columns(chunk: LogChunk) -> tuple[list[str], np.ndarray]:
    cols = [chunk.t[:, None], chunk.U, chunk.delta] + ([chunk.F] if chunk.F is not None else [])
    names = list(REQUIRED) + (list(OPTIONAL) if chunk.F is not None else [])
    return names, np.concatenate(cols, axis=1)


def write_log_csv(path: str | os.PathLike[str], chunks: Iterable[LogChunk] | LogChunk,
                  digits: int | None = None) -> int:
    """Write log chunks as a CSV log (``t, Uy, Uz, y, z[, Fy, Fz]``), atomically; returns the row count.

    digits as for :func:`write_csv_atomic` (None: exact round trip)."""
    if isinstance(chunks, LogChunk):
        chunks = [chunks]
    it = iter(chunks)
    first = next(it)
    names, block = _log_columns(first)

    def gen() -> Iterator[np.ndarray]:
        yield block
        for ch in it:
            yield _log_columns(ch)[1]

    return write_csv_atomic(path, names, gen(), digits=digits)


def write_npy(path: str | os.PathLike[str], chunks: Iterable[LogChunk] | LogChunk) -> int:
    """Write log chunks in the binary format (2-D float64 C-order .npy, columns NPY_COLUMNS[:5 or 7]),
    streaming and atomically; returns the number of rows. The .npy header is written last, in a fixed
    128-byte slot (format version 1.0)."""
    if isinstance(chunks, LogChunk):
        chunks = [chunks]
    n = 0
    k = None
    with AtomicWriter(path, "wb") as f:
        f.write(b"\0" * 128)
        for ch in chunks:
            block = np.ascontiguousarray(_log_columns(ch)[1], dtype="<f8")
            if k is None:
                k = block.shape[1]
            elif block.shape[1] != k:
                raise ValueError("all chunks must have the same columns")
            f.write(block.tobytes())
            n += block.shape[0]
        _npy_header(f, n, k or 5)
    return n


# ---------------------------------------------------------------------------------------- progress
def progress(total: int | None, desc: str = "", quiet: bool = False, unit: str = "samples") -> Any:
    """A tqdm progress bar on stderr; disabled when ``quiet`` or when stderr is not a terminal.

    Use as a context manager and call ``.update(n)``; a disabled bar costs nothing.
    """
    from tqdm import tqdm

    disable = bool(quiet) or not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty())
    return tqdm(total=total, desc=desc, unit=unit, unit_scale=True, disable=disable, file=sys.stderr,
                leave=False, dynamic_ncols=True)
