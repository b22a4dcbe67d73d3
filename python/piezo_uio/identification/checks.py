"""The six calibration logs: their names, and the check that each one is what it claims to be.

Every log is checked for what it claims (excited axis, amplitude, duration, sample time, the other axis
at rest, force columns for the pushes); a wrong or unusable log raises :class:`LogError` naming the file.
All six must share one sample time.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
import scipy.fft
import scipy.optimize

from piezo_uio.errors import LogError
from piezo_uio.identification.compliance import quasi_static
from piezo_uio.identification.excitation import (
    MAX_SINE_HZ,
    MIN_AMPLITUDE_V,
    MIN_LOG_SAMPLES,
    MIN_PRE_SAMPLES,
    MIN_REST_SAMPLES,
)
from piezo_uio.identification.hysteresis_fit import rest_samples
from piezo_uio.limits import INPUT_LIMIT

__all__ = ["LOG_NAMES", "LOG_LABELS", "check_step_log", "check_sine_log", "check_push_log", "check_logs"]

#: the calibration logs, in the order of identify_model's arguments
LOG_NAMES = ("step_y", "step_z", "sine_y", "sine_z", "push_y", "push_z")
#: the logs as the user names them (the command line's options, the excitation profiles)
LOG_LABELS = {"step_y": "step-y", "step_z": "step-z", "sine_y": "quasistatic-y", "sine_z": "quasistatic-z",
              "push_y": "push-y", "push_z": "push-z"}

_MIN_AMPLITUDE_V = MIN_AMPLITUDE_V  #: smallest usable excitation [V] (the excitation profiles' bounds)
_REST_V = 0.05  #: an axis "at rest" stays within this [V] (or 2 % of the excitation)
_MIN_PRE_SAMPLES = MIN_PRE_SAMPLES  #: samples before a step (baseline)
_MIN_POST_S = 0.03  #: [s] after a step (the slowest real pole of the paper is 52 Hz: tau ~3 ms)
_MAX_SINE_HZ = MAX_SINE_HZ  #: a "quasi-static" sine
_TS_TOL = 1e-3  #: relative sample-time agreement between the logs
_MIN_FORCE_MN = 0.5  #: smallest usable push [mN]

_AXIS = {"y": 0, "z": 1}
_UNAME = ("Uy", "Uz")
_FNAME = ("Fy", "Fz")


def _sample_time(chunk, where) -> float:
    t = np.asarray(chunk.t, float)
    if t.size < MIN_LOG_SAMPLES:
        raise LogError(f"{where}: only {t.size} samples (at least {MIN_LOG_SAMPLES} needed)")
    return float(np.median(np.diff(t)))


def _complete(chunk, where, need_force=False):
    """Every sample usable: U, delta (and F for a push log) finite and within INPUT_LIMIT (a value beyond
    it is no measurement: invalid, as the observers take it), and no displacement spike."""
    bad = ~(np.abs(chunk.U) <= INPUT_LIMIT).all(axis=1) | ~(np.abs(chunk.delta) <= INPUT_LIMIT).all(axis=1)
    if need_force:
        if chunk.F is None:
            raise LogError(f"{where}: no force columns Fy, Fz: a push log needs the reference force sensor")
        bad |= ~(np.abs(chunk.F) <= INPUT_LIMIT).all(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise LogError(f"{where}: {int(bad.sum())} invalid samples (NaN, inf or beyond +-{INPUT_LIMIT:g} V, um, "
                       f"mN), first at sample {k + 1} (t = {chunk.t[k]:.6g} s): calibration logs must be complete")
    for i, name in enumerate("yz"):
        k = _spike(chunk.delta[:, i])
        if k is not None:
            raise LogError(f"{where}: {name} at sample {k + 1} (t = {chunk.t[k]:.6g} s) is a spike: "
                           f"{chunk.delta[k, i]:.6g} um between {chunk.delta[k - 1, i]:.6g} and "
                           f"{chunk.delta[k + 1, i]:.6g} um, beyond the whole range of the rest of the log; "
                           "a calibration log must hold measurements only (repair or cut that sample)")


_SPIKE_RANGES = 2.0  #: a sample further than this many ranges of the log from both neighbours is a spike
_SPIKE_MIN_RANGE_UM = 1.0  #: the range taken at least this [um] (a quantised axis at rest has range 0)


def _spike(d: np.ndarray) -> int | None:
    """The first isolated spike of displacement ``d``: a sample that jumps away from both its neighbours,
    in the same direction, by more than _SPIKE_RANGES times the range of the log (its 1st to 99th
    percentile, which one spike cannot move; at least _SPIKE_MIN_RANGE_UM); None when there is none. A
    step response moves from one level to another and stays (one neighbour follows it): never a spike."""
    if d.size < 3:
        return None
    lo, hi = np.percentile(d, [1.0, 99.0])
    limit = _SPIKE_RANGES * max(float(hi - lo), _SPIKE_MIN_RANGE_UM)
    up, down = d[1:-1] - d[:-2], d[1:-1] - d[2:]
    hit = (np.sign(up) == np.sign(down)) & (np.minimum(np.abs(up), np.abs(down)) > limit)
    k = np.flatnonzero(hit)
    return int(k[0]) + 1 if k.size else None


def _rest_limit(amplitude):
    return max(_REST_V, 0.02 * abs(amplitude))


def _check_other_axis(chunk, j, amplitude, where, kind):
    other = 1 - j
    mo = float(np.max(np.abs(chunk.U[:, other])))
    if mo > _rest_limit(amplitude):
        swapped = float(np.ptp(chunk.U[:, j])) < _MIN_AMPLITUDE_V
        hint = (f": this looks like a {kind}-{'yz'[other]} log (only {_UNAME[other]} moves)" if swapped
                else "")
        raise LogError(f"{where}: {_UNAME[other]} is not at rest (max |{_UNAME[other]}| = {mo:.4g} V); a "
                       f"{kind}-{'yz'[j]} log excites {_UNAME[j]} only{hint}")


def check_step_log(chunk, axis: str, where: str) -> dict:
    """A single voltage step on ``axis`` from rest; returns {k0, amplitude, level0, pre_s, post_s, Ts}."""
    j = _AXIS[axis]
    Ts = _sample_time(chunk, where)
    _complete(chunk, where)
    u = chunk.U[:, j]
    u0, u1 = float(u[0]), float(u[-1])
    amp = u1 - u0
    if abs(amp) < _MIN_AMPLITUDE_V:
        other = chunk.U[:, 1 - j]
        if abs(float(other[-1] - other[0])) >= _MIN_AMPLITUDE_V:
            raise LogError(f"{where}: {_UNAME[j]} does not step but {_UNAME[1 - j]} does: this looks like "
                           f"a step-{'yz'[1 - j]} log")
        raise LogError(f"{where}: no step on {_UNAME[j]} (from {u0:.4g} V to {u1:.4g} V; at least "
                       f"{_MIN_AMPLITUDE_V} V needed)")
    _check_other_axis(chunk, j, amp, where, "step")
    tol = 0.01 * abs(amp) + 1e-3
    at0 = np.abs(u - u0) <= tol
    at1 = np.abs(u - u1) <= tol
    if not np.all(at0 | at1):
        k = int(np.flatnonzero(~(at0 | at1))[0])
        raise LogError(f"{where}: {_UNAME[j]} is not a single step (sample {k + 1}, t = {chunk.t[k]:.6g} s: "
                       f"{u[k]:.4g} V is neither {u0:.4g} nor {u1:.4g} V)")
    k0 = int(np.flatnonzero(at1 & ~at0)[0]) if np.any(at1 & ~at0) else int(np.argmax(at1))
    if np.any(~at1[k0:]):
        raise LogError(f"{where}: {_UNAME[j]} steps more than once (a step log holds one step)")
    if abs(u0) > _rest_limit(amp):
        raise LogError(f"{where}: the step does not start from rest ({_UNAME[j]} = {u0:.4g} V before it)")
    if k0 < _MIN_PRE_SAMPLES:
        raise LogError(f"{where}: only {k0} samples before the step (at least {_MIN_PRE_SAMPLES} needed for "
                       "the baseline)")
    post = (u.size - k0) * Ts
    if post < _MIN_POST_S:
        raise LogError(f"{where}: only {post * 1e3:.3g} ms after the step (at least {_MIN_POST_S * 1e3:g} ms "
                       "needed to settle)")
    d = chunk.delta[:, j]
    noise = float(np.std(d[:k0])) if k0 > 2 else 0.0
    change = abs(float(np.mean(d[-max(5, (u.size - k0) // 10):]) - np.mean(d[:k0])))
    if change < max(10 * noise, 1e-3):
        raise LogError(f"{where}: no response of {'yz'[j]} to the step (change {change:.3g} um, noise "
                       f"{noise:.3g} um): is the sensor connected?")
    return {"k0": k0, "amplitude_V": amp, "pre_s": k0 * Ts, "post_s": post, "Ts": Ts,
            "samples": int(u.size)}


def check_sine_log(chunk, axis: str, where: str) -> dict:
    """A quasi-static excitation on ``axis`` (a single sine, a decaying-amplitude sine, reversal curves,
    held steps: anything slow with turning points); returns {amplitude_V, frequency_hz (dominant),
    reversals, periods (reversals / 2), rest_samples, kind, Ts, samples}."""
    j = _AXIS[axis]
    Ts = _sample_time(chunk, where)
    _complete(chunk, where)
    u = chunk.U[:, j]
    amp = float(np.max(np.abs(u)))
    if amp < _MIN_AMPLITUDE_V:
        other = chunk.U[:, 1 - j]
        if float(np.max(np.abs(other))) >= _MIN_AMPLITUDE_V:
            raise LogError(f"{where}: {_UNAME[j]} is at rest but {_UNAME[1 - j]} moves: this looks like a "
                           f"quasistatic-{'yz'[1 - j]} log")
        raise LogError(f"{where}: no excitation on {_UNAME[j]} (max |{_UNAME[j]}| = {amp:.4g} V)")
    _check_other_axis(chunk, j, amp, where, "sine")
    t = chunk.t - chunk.t[0]
    act = np.flatnonzero(np.abs(u) > 1e-3 * amp)
    ua, ta = u[act[0]:], t[act[0]:]
    f0 = _dominant_frequency(ua, Ts)
    if f0 > _MAX_SINE_HZ:
        raise LogError(f"{where}: the excitation on {_UNAME[j]} is dominated by {f0:.3g} Hz; a quasi-static "
                       f"excitation (<= {_MAX_SINE_HZ:g} Hz; 0.1 Hz in the paper) is needed for Gamma")
    # turning points of the voltage, ignoring wiggles below 2 % of the amplitude
    rev = _reversals(ua, 0.02 * amp)
    if rev < 2:
        raise LogError(f"{where}: {_UNAME[j]} has {rev} turning point(s); at least 2 are needed (up and back "
                       "down: one period of a sine)")
    # a single sine? (the fit is only informative)
    kind = "quasi-static excitation"
    # (on at most ~1e5 samples of the log, as the turning points in _sine_periods: a label, not a fit of the
    # model, and a quasi-static excitation of <= _MAX_SINE_HZ keeps hundreds of samples per period there)
    step = max(1, ua.size // 100_000)
    ua, ta = ua[::step], ta[::step]
    try:
        w = 2 * math.pi * ta

        def resid(p):
            return p[0] * np.sin(w * p[1] + p[2]) + p[3] - ua

        def jac(p):  # (analytic: one pass over the log per iteration instead of five)
            th = w * p[1] + p[2]
            c = p[0] * np.cos(th)
            return np.column_stack([np.sin(th), c * w, c, np.ones_like(th)])

        sol = scipy.optimize.least_squares(resid, [amp, f0, 0.0, 0.0], jac=jac,
                                           x_scale=[amp, max(f0, 1e-3), 1.0, amp], max_nfev=50)
        if float(np.sqrt(np.mean(sol.fun ** 2))) <= 0.05 * abs(sol.x[0]):
            kind = "sine"
    except (ValueError, np.linalg.LinAlgError):
        pass
    nrest = rest_samples(u)
    return {"amplitude_V": amp, "frequency_hz": f0, "periods": _sine_periods(u, Ts, amp, f0), "reversals": int(rev),
            "rest_samples": int(nrest), "starts_at_rest": bool(nrest >= MIN_REST_SAMPLES), "kind": kind,
            "Ts": Ts, "samples": int(u.size)}


def _dominant_frequency(u, Ts: float) -> float:
    """The frequency [Hz] of the largest peak of the spectrum of u (its mean removed, DC left out): the
    largest bin of an FFT of a fast length (no padding), then the largest of _ZOOM_POINTS frequencies over +-1 bin around it (1/16 of a bin apart, as a zero-padded
    FFT of 16 times the length would give), the spectrum there evaluated on sums of blocks of samples
    short against its period (phase error <= 2 pi 1e-3 / 2; the same peak as the full sum on the
    recommended logs and on random sines; for a quasi-static peak a hundredth of the cost of the padded
    FFT)."""
    x = u - np.mean(u)
    n = scipy.fft.next_fast_len(max(x.size, 2), real=True)
    spec = np.abs(scipy.fft.rfft(x, n, workers=1))
    if spec.size < 2:
        return 0.0
    k = int(np.argmax(spec[1:]) + 1)
    lo, hi = (k - 1) / (n * Ts), (k + 1) / (n * Ts)
    m = max(1, int(1e-3 / (hi * Ts)))  # samples per block: hi * m * Ts <= 1e-3 periods
    nb = x.size // m
    sums = np.r_[x[:nb * m].reshape(nb, m).sum(axis=1), x[nb * m:]]
    t = np.r_[(np.arange(nb) * m + 0.5 * (m - 1)), np.arange(nb * m, x.size)] * Ts
    freqs = np.linspace(lo, hi, _ZOOM_POINTS)
    mag = [abs(np.exp(-2j * np.pi * f * t) @ sums) for f in freqs]
    return float(freqs[int(np.argmax(mag))])


_ZOOM_POINTS = 33  #: frequencies of the zoom over +-1 bin of the spectrum's peak (1/16 of a bin apart)
_HOLD_S = 0.05  #: [s] a held voltage (the quasistatic profile's creep steps) lasts at least this


def _sine_periods(u, Ts: float, amp: float, f0: float) -> float:
    """The periods of the oscillating part of a quasi-static log, to a quarter: after its last held
    voltage (the quasistatic profile's creep steps are not periods) to the end of the motion, at the rate
    of its turning points: 5 for the profile's 5-period decaying sine, 1.25 for the paper's 1.25 periods."""
    moving = np.flatnonzero(np.abs(u) > 1e-3 * amp)
    if moving.size == 0:
        return 0.0
    first, last = int(moving[0]), int(moving[-1]) + 1
    # holds: runs of windows flat within 0.5 % of the amplitude lasting 0.1 / f0 or more (a sine's crest
    # stays that flat for 0.03 / f0 only)
    w = max(2, int(round(min(_HOLD_S, 0.01 / max(f0, 1e-6)) / Ts)))
    n = (last - first) // w
    if n >= 2:
        win = u[first:first + n * w].reshape(n, w)
        flat = np.r_[False, np.ptp(win, axis=1) < 0.005 * amp, False]
        edges = np.flatnonzero(np.diff(flat.astype(np.int8)))
        runs = edges.reshape(-1, 2)  # [start, end) in windows
        long = runs[(runs[:, 1] - runs[:, 0]) * w * Ts >= 0.1 / max(f0, 1e-6)]
        # the last hold followed by a large motion (the decaying sine's tail is flat too, but nothing follows)
        for _s, e in long[::-1]:
            if e < n and float(np.max(np.abs(u[first + int(e) * w:last]))) >= 0.5 * amp:
                first += int(e) * w
                break
    step = max(1, (last - first) // 100_000)  # (the turning points of a slow excitation on a coarser grid)
    seg = u[first:last:step]
    turns = _turning_points(seg, 0.02 * amp)
    if len(turns) < 2:
        return len(turns) / 2.0
    half = (turns[-1] - turns[0]) / (len(turns) - 1)  # samples per half period
    return round(seg.size / (2 * half) * 4) / 4


def _turning_points(u, tol: float) -> list[int]:
    """Indices of the turning points of u, ignoring wiggles smaller than ``tol`` (a zig-zag filter)."""
    ext, ext_i, direction, out = float(u[0]), 0, 0, []
    for i, x in enumerate(u.tolist()):
        if direction == 0:
            if abs(x - ext) > tol:
                direction, ext, ext_i = (1 if x > ext else -1), x, i
        elif (x - ext) * direction > 0:
            ext, ext_i = x, i
        elif (ext - x) * direction > tol:
            out.append(ext_i)
            direction, ext, ext_i = -direction, x, i
    return out


def _reversals(u, tol: float) -> int:
    """Turning points of u, ignoring wiggles smaller than ``tol`` (a zig-zag filter)."""
    ext, direction, n = float(u[0]), 0, 0
    for x in u[:: max(1, u.size // 200_000)].tolist():
        if direction == 0:
            if abs(x - ext) > tol:
                direction, ext = (1 if x > ext else -1), x
        elif (x - ext) * direction > 0:
            ext = x
        elif (ext - x) * direction > tol:
            n += 1
            direction, ext = -direction, x
    return n


def check_push_log(chunk, axis: str, where: str) -> dict:
    """U = 0 and pushes on ``axis`` with the force sensor; returns {max_force_mN, Ts, quasi_static}."""
    j = _AXIS[axis]
    Ts = _sample_time(chunk, where)
    _complete(chunk, where, need_force=True)
    mu = float(np.max(np.abs(chunk.U)))
    if mu > _REST_V:
        raise LogError(f"{where}: the voltages are not 0 (max |U| = {mu:.4g} V): push logs are taken at U = 0")
    F = chunk.F
    fj, fo = float(np.ptp(F[:, j])), float(np.ptp(F[:, 1 - j]))
    if fj < _MIN_FORCE_MN:
        if fo >= _MIN_FORCE_MN:
            raise LogError(f"{where}: no push on {_FNAME[j]} but on {_FNAME[1 - j]}: this looks like a "
                           f"push-{'yz'[1 - j]} log")
        raise LogError(f"{where}: no push on {_FNAME[j]} (range {fj:.3g} mN; at least {_MIN_FORCE_MN} mN)")
    if fo > 0.3 * fj:
        raise LogError(f"{where}: {_FNAME[1 - j]} moves too ({fo:.3g} mN against {fj:.3g} mN on "
                       f"{_FNAME[j]}): a push-{axis} log pushes on {axis} only")
    qs = quasi_static(F, Ts)
    if qs.sum() < 0.05 * qs.size or qs.sum() < 100:
        raise LogError(f"{where}: too few quasi-static samples ({int(qs.sum())}): the pushes must be slow "
                       "or held")
    return {"max_force_mN": float(np.max(np.abs(F[:, j]))), "Ts": Ts, "quasi_static_samples": int(qs.sum()),
            "samples": int(F.shape[0])}


_CHECKS = {"step": check_step_log, "sine": check_sine_log, "push": check_push_log}


def check_logs(chunks: Mapping[str, Any], names: Mapping[str, str]) -> tuple[dict, float]:
    """Every log of LOG_NAMES given checked by its kind -> ({name: check result}, the common sample time [s])."""
    checks = {}
    for k in LOG_NAMES:
        if k not in chunks:  # (the pushes, with a known compliance)
            continue
        kind, ax = k.split("_")
        checks[k] = _CHECKS[kind](chunks[k], ax, f"{names[k]} (given as the {LOG_LABELS[k]} log)")
    Ts = checks["step_y"]["Ts"]
    for k in checks:
        if abs(checks[k]["Ts"] - Ts) > _TS_TOL * Ts:
            raise LogError(f"{names[k]}: sample time {checks[k]['Ts']:.6g} s differs from "
                           f"{names['step_y']}'s {Ts:.6g} s (all calibration logs must share one)")
    return checks, Ts
