"""The time base of a log: the sample time, the checks of t, and resampling onto a uniform grid.

Sample time: estimated from the first :data:`TS_WINDOW` intervals (median of the differences, then the mean
over that window when it is uniform, which is more precise when t is quantised, e.g. absolute time stamps).
Every interval must lie within :data:`UNIFORMITY_TOLERANCE` x Ts of it (a gap or a jitter is an error).
``expected_ts`` that differs by more than ``ts_tolerance`` (relative) is an error naming both values,
unless resampling: then the log is resampled (streaming) onto the grid ``t0 + k * Ts`` (the expected Ts
or, when not given, the estimated one) by linear interpolation between neighbouring samples; grid points
inside a gap longer than :data:`GAP_FACTOR` raw sample times, or next to an invalid sample, are NaN
(invalid); the uniformity check is then off (gaps and jitter are repaired). A grid point that falls
exactly on a sample copies it.
"""

from __future__ import annotations

import math
from typing import Iterable, Iterator

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.logs.blocks import RawBlock, interval_range, quiet_fp

__all__ = ["TS_WINDOW", "UNIFORMITY_TOLERANCE", "GAP_FACTOR", "estimate_ts", "sample_time", "time_error",
           "resample"]

TS_WINDOW = 10_000  #: number of intervals at the start of the log used to estimate the sample time
UNIFORMITY_TOLERANCE = 0.5  #: every interval must be within this fraction of Ts of Ts
GAP_FACTOR = 1.5  #: when resampling, raw intervals longer than this x Ts are gaps (NaN)


@quiet_fp
def estimate_ts(t: np.ndarray) -> float:
    """Median interval; the mean over the window instead when every interval is near the median."""
    d = np.diff(t)
    med = float(np.median(d))
    if np.all(np.abs(d - med) <= UNIFORMITY_TOLERANCE * med):
        return float((t[-1] - t[0]) / (t.shape[0] - 1))
    return med


def sample_time(path: str, ts_raw: float, expected_ts: float | None, ts_tolerance: float,
                resample: bool) -> float:
    """The sample time of the data as yielded, from the log's estimated ``ts_raw``: ``expected_ts`` when
    resampling to it, else ``ts_raw``, which must then be within ``ts_tolerance`` (relative) of
    ``expected_ts`` when that is given (LogError naming both)."""
    if expected_ts is not None:
        if abs(ts_raw - expected_ts) > ts_tolerance * expected_ts and not resample:
            raise LogError(
                f"{path}: sample time {ts_raw:.9g} s of the log differs from the expected "
                f"{expected_ts:.9g} s by {abs(ts_raw / expected_ts - 1) * 100:.3g} % "
                f"(more than {ts_tolerance * 100:.3g} %); resample to use it anyway"
            )
    if resample and expected_ts is not None:
        return float(expected_ts)
    return ts_raw


@quiet_fp
def time_error(raw: RawBlock, prev_t: float | None, prev_line: int | None, ts: float | None, base: int,
               path: str, t_name: str) -> tuple[int, LogError] | None:
    """The first time error in ``raw`` (index, error), given the previous sample's time ``prev_t`` (None at
    the start; on line ``prev_line`` for CSV): a t that is not finite, or not after the one before, and,
    when ``ts`` is given, an interval off ``ts`` by more than :data:`UNIFORMITY_TOLERANCE` x ``ts``.
    ``base``: the samples before ``raw``; ``t_name``: the name of the t column in the file."""
    t = raw.t
    n = t.shape[0]
    if n == 0:
        return None
    off = 0 if prev_t is None else 1  # d[k] is the interval ending at sample k + 1 - off
    check_uniform = ts is not None
    # quick test from the extreme intervals: a non-finite t makes some interval NaN or +-inf
    if n - 1 + off == 0:
        if math.isfinite(t[0]):
            return None
    else:
        dmin, dmax = interval_range(raw, prev_t)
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
    where = raw.where(i, base)
    if kind == "t":
        return i, LogError(f"{path}: {where}, column {t_name}: time is not finite ({float(t[i])!r})")
    before = float(t[i - 1]) if i > 0 else float(prev_t)  # type: ignore[arg-type]
    if i > 0:
        pwhere = raw.where(i - 1, base)
    else:
        pwhere = f"line {prev_line}" if prev_line is not None else f"sample {base}"
    if kind == "order":
        verb = "repeats" if float(t[i]) == before else "goes backwards"
        return i, LogError(
            f"{path}: {where}, column {t_name}: time {verb} "
            f"(t = {float(t[i])!r} s after {before!r} s on {pwhere})"
        )
    return i, LogError(
        f"{path}: {where}, column {t_name}: sample interval {float(t[i]) - before:.6g} s "
        f"(since {pwhere}) is not the sample time {ts:.6g} s (a gap or jitter; resample to repair it)"
    )


def resample(raws: Iterable[RawBlock], t0: float, ts: float, ts_raw: float) -> Iterator[RawBlock]:
    """The blocks ``raws`` (raw sample time ``ts_raw``) interpolated linearly onto ``t0 + k * ts``,
    streaming (one raw sample carried between blocks)."""
    gap = GAP_FACTOR * ts_raw
    k_next = 0
    carry: RawBlock | None = None
    for raw in raws:
        blk = raw if carry is None else RawBlock.concat([carry, raw])
        t = blk.t
        k_stop = int(math.floor((t[-1] - t0) / ts * (1 + 1e-12))) + 1
        if k_stop > k_next:
            tg = t0 + np.arange(k_next, k_stop) * ts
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
                out = RawBlock(tg, interp(blk.U), interp(blk.delta), None if blk.F is None else interp(blk.F), None)
            yield out
            k_next = k_stop
        carry = blk.part(len(blk) - 1, len(blk))
        carry.lines = None
