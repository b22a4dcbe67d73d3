"""Reading a log: :func:`open_log` / :class:`LogReader` stream it in checked chunks, :func:`read_log` reads it whole.

Formats: CSV, MATLAB .mat (v5 and v7.3; ControlDesk and Simulink structs), the binary .npy, MDF4, TDMS,
HDF5, Parquet and Feather (:mod:`~piezo_uio.logs.formats` chooses the reader; each format's rules are in
its module). The columns and units are those of :mod:`~piezo_uio.logs.schema`; a column mapping
(:mod:`~piezo_uio.logs.columns`, :mod:`~piezo_uio.logs.signals`) reads other names; units the file gives
are converted (:mod:`~piezo_uio.logs.units`, once per block, before any check). The time base is
checked, or the log resampled, as :mod:`~piezo_uio.logs.timebase` says.

NaN, inf or empty cells in U, y, z, F are invalid samples, counted in ``LogReader.stats``; a non-finite t
is an error. Voltages beyond +-10 V are a warning, collected in ``LogReader.warnings`` (and logged to the
``piezo_uio.logs.reader`` logger) for the command line to print.

Every problem with the input raises :class:`piezo_uio.errors.LogError` with a one-line message naming the
file and, where there is one, the line (1-based, as in a text editor; for .mat/.npy the sample, 1-based)
and the column. The first error in file order is the one reported, whatever the chunk size.

Chunks: :meth:`LogReader.iter_chunks` yields :class:`LogChunk` of at most ``chunk_size`` samples (sizes
vary; ``first_row`` gives each chunk's position). Memory stays at a few chunks whatever the file size
(except MATLAB v5 files, whose wanted variables are read whole; use v7.3, CSV or .npy for very long logs).
"""

from __future__ import annotations

import logging
import math
import os
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.logs.blocks import PendingError, RawBlock, block_summary, quiet_fp
from piezo_uio.logs.columns import parse_column_map
from piezo_uio.logs.formats import open_source
from piezo_uio.logs.schema import ALL_COLUMNS, REQUIRED, VOLTAGE_LIMIT, LogChunk, LogInfo, LogStats
from piezo_uio.logs.timebase import TS_WINDOW, estimate_ts, resample, sample_time, time_error
from piezo_uio.logs.units import implausible, order_warnings, scale_blocks

__all__ = ["LogReader", "open_log", "read_log"]

_LOG = logging.getLogger(__name__)
_LOG.addHandler(logging.NullHandler())  # silent unless the application configures logging


class LogReader:
    """An open log, streamed in chunks of at most ``chunk_size`` samples; see :func:`open_log`.

    Attributes: ``info`` (:class:`LogInfo`), ``stats`` (:class:`LogStats`, complete after the last chunk),
    ``warnings`` (one-line messages for the CLI to print, complete after the last chunk). Use it as a
    context manager (or call :meth:`close`). :meth:`iter_chunks` (or iterating the reader) may be done once.
    """

    def __init__(self, path: str | os.PathLike[str], columns: str | Mapping[str, str] | None = None,
                 expected_ts: float | None = None, ts_tolerance: float = 1e-3, resample: bool = False,
                 chunk_size: int = 1_000_000, required: Sequence[str] = REQUIRED,
                 ranges: Mapping[str, float] | None = None, _block_bytes: int | None = None,
                 voltage_limit: float | None = VOLTAGE_LIMIT, log_warnings: bool = True):
        self.path = os.fspath(path)
        self._ranges = _check_ranges(ranges)
        if voltage_limit is not None and not (math.isfinite(voltage_limit) and voltage_limit > 0):
            raise ValueError(f"voltage_limit must be a positive number or None, got {voltage_limit!r}")
        self._vlimit = math.inf if voltage_limit is None else float(voltage_limit)
        self._log_warnings = bool(log_warnings)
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
        self._src = open_source(self.path, mapping, self.chunk_size, _block_bytes, required)
        self._t_name = self._src.columns.get("t", "t")
        self._blocks = scale_blocks(self._src.blocks(), self._src.factors)
        self._notes: list[str] = []
        try:
            self._open(expected_ts, ts_tolerance, resample)
        except BaseException:
            self.close()
            raise

    @quiet_fp
    def _open(self, expected_ts: float | None, ts_tolerance: float, resample: bool) -> None:
        src = self._src
        head, pending = self._read_window()
        t = np.concatenate([r.t for r in head])[: TS_WINDOW + 1]
        ts_raw = estimate_ts(t)
        self._ts_raw = ts_raw
        ts = sample_time(self.path, ts_raw, expected_ts, ts_tolerance, resample)
        self._resample = bool(resample)
        if src.format == "csv":
            n_exact, est = None, src.estimated_rows(pending is None)
        else:
            n_exact = est = src.n
        self._t0 = float(t[0])
        self.info = LogInfo(
            path=self.path, format=src.format, n_samples=n_exact, n_samples_estimate=int(est),
            sample_time=ts, raw_sample_time=ts_raw, t_start=self._t0, has_force=src.has_force,
            columns=dict(src.columns), resampled=self._resample, units=dict(src.units),
        )
        self._notes = implausible(head, src.columns, src.units, self.path, self._ranges)
        if getattr(src, "positional", False):
            self._notes += order_warnings(head, self.path, self._ranges)
        # check the window here, so that errors near the start surface at open time
        self._head = [self._check(r) for r in head]
        if pending is not None:
            raise pending

    # ---- reading and checking
    def _read_window(self) -> tuple[list[RawBlock], LogError | None]:
        """Raw blocks until TS_WINDOW + 1 samples (or the end, or an error) for the sample-time estimate.

        The window stops before the first error that does not depend on Ts (bad row, non-finite or
        non-increasing t), so that the estimate, and hence every later check, does not depend on how the
        file is cut into blocks.
        """
        head: list[RawBlock] = []
        count = 0
        pending = None
        while count < TS_WINDOW + 1:
            try:
                raw = next(self._blocks)
            except StopIteration:
                break
            except PendingError as p:
                pending = p.error
                if p.raw is not None and len(p.raw):
                    head.append(p.raw)
                break
            head.append(raw)
            count += len(raw)
        prev_t, prev_line = None, None
        for b, raw in enumerate(head):
            err = time_error(raw, prev_t, prev_line, None, sum(len(r) for r in head[:b]), self.path,
                             self._t_name)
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

    def _check(self, raw: RawBlock) -> RawBlock:
        """All checks of one raw block in file order, and the counts; raises on an error."""
        err = time_error(raw, self._prev_t, self._prev_line, None if self._resample else self._ts_raw,
                         self._raw_rows, self.path, self._t_name)
        if err is not None:
            self._count(raw.head(err[0]))
            raise err[1]
        self._count(raw)
        self._raw_rows += len(raw)
        self._prev_t = float(raw.t[-1])
        self._prev_line = None if raw.lines is None else int(raw.lines[-1])
        return raw

    @quiet_fp
    def _count(self, raw: RawBlock) -> None:
        """Non-finite values per column and voltages beyond the limit (in the file's samples)."""
        if not len(raw):
            return
        st = self.stats
        raw.all_valid = True
        summ = block_summary(raw)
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
        if umax <= self._vlimit and umin >= -self._vlimit:
            return
        for j, canon in enumerate(("Uy", "Uz")):
            col = U[:, j]
            with np.errstate(invalid="ignore"):
                over = np.abs(col) > self._vlimit
            k = int(np.count_nonzero(over))
            if k:
                if canon not in st.over_voltage:
                    self._over_first[canon] = raw.where(int(np.argmax(over)), self._raw_rows)
                st.over_voltage[canon] = st.over_voltage.get(canon, 0) + k
                st.max_abs_voltage[canon] = max(st.max_abs_voltage.get(canon, 0.0),
                                                float(np.max(np.abs(col[over]))))

    @property
    def warnings(self) -> list[str]:
        """One-line warnings (implausible magnitudes without a unit, columns read by position that look
        out of order, voltages beyond +-10 V) for the samples read so far."""
        out = list(self._notes)
        for canon in ("Uy", "Uz"):
            k = self.stats.over_voltage.get(canon)
            if k:
                name = self._src.columns.get(canon, canon)
                out.append(
                    f"{self.path}: column {name}: {k} sample(s) beyond +-{self._vlimit:g} V, the first on "
                    f"{self._over_first[canon]} (max |{name}| = {self.stats.max_abs_voltage[canon]:.6g} V)"
                )
        return out

    def _raw_stream(self) -> Iterator[RawBlock]:
        head, self._head = self._head, []
        yield from head
        while True:
            try:
                raw = next(self._blocks)
            except StopIteration:
                return
            except PendingError as p:
                if p.raw is not None and len(p.raw):
                    yield self._check(p.raw)
                raise p.error from None
            yield self._check(raw)

    def iter_chunks(self) -> Iterator[LogChunk]:
        """Yield consecutive :class:`LogChunk` of at most ``chunk_size`` samples each.

        The sizes may vary (a chunk never spans two of the reader's blocks, which saves a copy); CSV
        blocks adapt to hold about ``chunk_size`` rows.
        """
        if self._started:
            raise RuntimeError("LogReader.iter_chunks() can be called only once")
        self._started = True
        cs = self.chunk_size
        stream: Iterator[RawBlock] = self._raw_stream()
        if self._resample:
            stream = resample(stream, self._t0, self.info.sample_time, self._ts_raw)
        try:
            for raw in stream:
                for start in range(0, len(raw), cs):
                    yield self._emit(raw.part(start, start + cs) if len(raw) > cs else raw)
            self.info.n_samples = self.stats.n_samples
            for w in self.warnings if self._log_warnings else ():
                _LOG.warning("%s", w)
        finally:
            self.close()

    @quiet_fp
    def _emit(self, raw: RawBlock) -> LogChunk:
        st = self.stats
        n = len(raw)
        ch = LogChunk(t=raw.t, U=raw.U, delta=raw.delta, F=raw.F, first_row=st.n_samples, lines=raw.lines)
        if not raw.all_valid and not all(block_summary(raw)[2:4]):
            st.n_invalid += int(n - np.count_nonzero(ch.valid))
        st.n_samples += n
        st.duration = float(raw.t[-1] - self._t0)
        return ch

    def __iter__(self) -> Iterator[LogChunk]:
        return self.iter_chunks()

    def read_all(self) -> LogChunk:
        """The whole log as one chunk (first_row 0)."""
        chunks = list(self.iter_chunks())
        raw = RawBlock.concat([RawBlock(c.t, c.U, c.delta, c.F, c.lines) for c in chunks])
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
            src.close()

    def __enter__(self) -> "LogReader":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _check_ranges(ranges: Mapping[str, float] | None) -> dict[str, float] | None:
    if ranges is None:
        return None
    if not isinstance(ranges, Mapping):
        raise ValueError(f"ranges must be a mapping of Uy, Uz, y, z to magnitudes, got {type(ranges).__name__}")
    out = {}
    for c, v in ranges.items():
        if c not in ("Uy", "Uz", "y", "z"):
            raise ValueError(f"ranges: unknown column {c!r} (expected Uy, Uz, y, z)")
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not (math.isfinite(v) and v > 0):
            raise ValueError(f"ranges[{c!r}] must be a positive number, got {v!r}")
        out[c] = float(v)
    return out


def open_log(path: str | os.PathLike[str], columns: str | Mapping[str, str] | None = None,
             expected_ts: float | None = None, ts_tolerance: float = 1e-3, resample: bool = False,
             chunk_size: int = 1_000_000, required: Sequence[str] = REQUIRED,
             ranges: Mapping[str, float] | None = None, voltage_limit: float | None = VOLTAGE_LIMIT,
             log_warnings: bool = True) -> LogReader:
    """Open a log (CSV, .mat, .npy, MDF4, TDMS, HDF5, Parquet, Feather) for streaming (see
    :mod:`piezo_uio.logs.reader`).

    required: the columns that must exist (default t, Uy, Uz, y, z); a missing non-required one reads as
    NaN (e.g. ``required=("t", "Uy", "Uz")`` for the input of ``simulate``, which has no y, z).
    columns: mapping canonical -> file name, as a dict or ``"y=disp_y,Uy=V1"``. expected_ts: the
    observer's sample time (s); a log whose Ts differs by more than ts_tolerance (relative) is refused with
    a LogError, unless resample=True (then it is resampled onto the expected grid). The header, the column
    names, the sample time and the first ~10^4 samples are checked here, so most bad files fail at open;
    later errors are raised by iter_chunks. ranges: the magnitudes a log of the model should have
    (:func:`piezo_uio.hysteresis.front_end.model_ranges`; a column left out, or every one by default:
    fixed ranges), for the warnings on columns without a unit that look like another unit or another
    order. voltage_limit: |U| beyond it [V] is a warning (default the +-10 V drive range; None: no check,
    for a caller that checks the model's calibrated range instead). log_warnings: False when the caller
    prints ``reader.warnings`` itself (the warnings are then not also logged). Raises LogError on bad
    input, ValueError on bad arguments.
    """
    return LogReader(path, columns=columns, expected_ts=expected_ts, ts_tolerance=ts_tolerance,
                     resample=resample, chunk_size=chunk_size, required=required, ranges=ranges,
                     voltage_limit=voltage_limit, log_warnings=log_warnings)


def read_log(path: str | os.PathLike[str], **kw: Any) -> LogChunk:
    """The whole log as one :class:`LogChunk` (keywords as for :func:`open_log`)."""
    with open_log(path, **kw) as reader:
        return reader.read_all()

