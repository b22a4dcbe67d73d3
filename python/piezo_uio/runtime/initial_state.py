"""The hysteresis memory state an estimate starts from, found from the first samples of a log.

A piezo stack sits where its last experiment left it (remanent polarisation): an observer that starts
its front end demagnetised then reads the remanent displacement as a force (a constant bias equal to
the remanence over the compliance). Assumption (stated in the estimate's summary): **the log starts at
rest with no contact** (the voltages at 0 V and no force for its first :data:`REST_WINDOW_S`). Then the
measured displacement there is the remanent displacement, and the state is the one of an earlier
excursion v = (v_y, v_z) (:mod:`piezo_uio.hysteresis.initial_state`) whose displacement at rest,
sum_j Gamma_ij(v_j) (D has unit DC gain), matches it. The state, not only the offset, is what counts:
the branches of the next excursions start from it.

:func:`find_initial_state` chooses v on a grid of the calibrated voltage range (each transfer's
remanence is a curve in its own input's v; the two axes are solved together; a state that no voltage
in that range could have produced is not searched); :func:`start_core` starts a compiled observer
there (``Observer::start_at_rest`` of the C++ core: the front end in the excursion's state, creep
settled, then :func:`settle_samples` samples at rest that lead the observer's state to its steady
state on the displacement measured at rest). A known contact force at the start (``initial_force``)
is taken out of the displacement at rest before the search (the static compliance), and the observer
then settles on the measurement, so it starts estimating that force. Firmware does the same during
its first milliseconds at rest: it averages the displacement and calls ``piezo_uio_start_at_rest``
(the C API: the same search in C++ over the compiled-in voltage range, then the same settling).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from piezo_uio.errors import PiezoUIOError
from piezo_uio.hysteresis.initial_state import start_operator
from piezo_uio.model.conventions import TRANSFERS, input_index, output_index

__all__ = ["REST_WINDOW_S", "InitialState", "find_initial_state", "settle_samples", "start_core", "excursion_input",
           "rest_target", "search_range"]

REST_WINDOW_S = 0.02  #: [s] the first samples of a log used to find its initial state
_MIN_REST = 20  #: samples at rest needed
_GRID = 201  #: excursions tried per input over the calibrated range
_RAMP_S = 0.05  #: [s] each ramp of the excursion played into the observer
_SETTLE_S = 1.0  #: [s] of hold after it, at least (the lightly damped modes decay in ~0.1 s)
_SETTLE_CREEP = 5.0  #: times the longest creep time constant, for the hold
_SETTLE_MAX_S = 10.0
_VOLTAGE_AT_REST = 5e-3  #: [V] |U| up to this counts as 0 V (a slow start barely moves the actuator)


@dataclass
class InitialState:
    """The initial state of a log: ``excursion`` (2,) [V] (v_y, v_z; 0 = demagnetised), ``remanent``
    (2,) [um] the model's displacement at rest in that state, ``measured`` (2,) [um] the mean
    displacement over the rest window, ``samples`` in that window, ``explained`` (the residual within
    the noise), ``warning`` (one line, or None), ``note`` (why no state was looked for: a log whose
    voltages do not start at 0 V, or None)."""

    excursion: np.ndarray
    remanent: np.ndarray
    measured: np.ndarray
    samples: int
    explained: bool
    warning: str | None = None
    note: str | None = None
    at_rest: bool = False  #: the state was searched from samples at rest (the observer settles on them)
    initial_force: np.ndarray | None = None  #: [mN] a known contact force at the start, or None

    def summary(self) -> dict:
        f = self.initial_force
        assumption = ("the log starts at rest with no contact" if f is None else
                      "the log starts at rest in contact with the known force " + " / ".join(f"{x:g}" for x in f) + " mN")
        return {"assumption": assumption,
                "excursion_V": [float(x) for x in self.excursion],
                "remanent_um": [float(x) for x in self.remanent],
                "measured_at_rest_um": [float(x) for x in self.measured],
                "rest_samples": int(self.samples), "explained": bool(self.explained), "at_rest": bool(self.at_rest),
                "warning": self.warning,
                "note": self.note} | ({} if f is None else {"initial_force_mN": [float(x) for x in f]})


def _demagnetised(measured, n, warning, note=None) -> InitialState:
    z = np.zeros(2)
    return InitialState(z, z.copy(), np.asarray(measured, float), n, False, warning, note)


def find_initial_state(hysteresis: dict, sample_time: float, U, delta, voltage_range=None,
                       window_s: float = REST_WINDOW_S, force_shift=None) -> InitialState:
    """The earlier excursion whose remanent displacement explains the first ``window_s`` of a log.

    hysteresis: {key: parameter object} (a model's, DC-normalised); U, delta (N, 2) [V], [um]: the
    log's first samples (more are ignored); voltage_range: {"Uy": (lo, hi), "Uz": (lo, hi)} [V] to search
    (default: the thresholds / edges of the operators). When the log does not start at rest (voltages
    not at 0 V, or the displacement moving) or the remanence cannot explain the displacement (in
    contact, a sensor offset, outside the calibrated range), the state is the demagnetised one and
    ``warning`` says why in one line. ``force_shift`` (2,) [um]: what a known contact force takes away
    from the displacement at rest (:func:`rest_target`), added to the measurement before the search."""
    U = np.asarray(U, float)
    delta = np.asarray(delta, float)
    if U.ndim != 2 or U.shape[1] != 2 or delta.shape != U.shape:
        raise PiezoUIOError(f"initial state: U and delta must be (N, 2) of one length, got {U.shape} and {delta.shape}")
    ts = float(sample_time)
    if not (ts > 0 and math.isfinite(ts)):
        raise PiezoUIOError(f"initial state: sample_time must be > 0 s, got {sample_time!r}")
    n = min(U.shape[0], max(_MIN_REST, int(round(window_s / ts))))
    at_zero = np.all(np.abs(U[:n]) <= _VOLTAGE_AT_REST, axis=1) & np.all(np.isfinite(delta[:n]), axis=1)
    k = int(np.argmin(at_zero)) if not np.all(at_zero) else n
    d = delta[:k]
    measured = d.mean(axis=0) if k else np.full(2, np.nan)
    if k < _MIN_REST:
        # a log that starts mid-experiment: nothing to find the state from (noted in the summary, no warning)
        return _demagnetised(measured, k, None, f"the log does not start at rest ({k} samples at 0 V, {_MIN_REST} "
                                                "needed): the estimate starts from the demagnetised state")
    noise = d.std(axis=0)
    q = max(k // 4, 1)
    drift = np.abs(d[-q:].mean(axis=0) - d[:q].mean(axis=0))
    if np.any(drift > np.maximum(6 * noise / math.sqrt(q), 0.05)):
        return _demagnetised(measured, k, "the log starts in motion (the displacement drifts by "
                             + " / ".join(f"{x:.3g}" for x in drift) + " um over its first samples): the "
                             "estimate starts from the demagnetised state")
    grids = [np.linspace(lo, hi, _GRID) for lo, hi in search_range(hysteresis, voltage_range)]
    # the remanent displacement of every transfer over its input's grid: R[i] = Ry(v_y) + Rz(v_z)
    curves = {key: np.array([_remanence(hysteresis[key], ts, v) for v in grids[input_index(key)]])
              for key in TRANSFERS}
    pred = np.zeros((_GRID, _GRID, 2))  # [vy index, vz index, output]
    for key in TRANSFERS:
        i, j = output_index(key), input_index(key)
        pred[:, :, i] += curves[key][:, None] if j == 0 else curves[key][None, :]
    shift = np.zeros(2) if force_shift is None else np.asarray(force_shift, float).reshape(2)
    target = measured + shift
    cost = np.sum((pred - target) ** 2, axis=2)
    a, b = np.unravel_index(int(np.argmin(cost)), cost.shape)
    v = np.array([grids[0][a], grids[1][b]])
    rem = pred[a, b]
    # then between the grid's neighbours, continuously (the remanence is a monotone, continuous curve)
    step = np.array([grids[0][1] - grids[0][0], grids[1][1] - grids[1][0]])
    lo_b = np.maximum(v - step, [grids[0][0], grids[1][0]])
    hi_b = np.minimum(v + step, [grids[0][-1], grids[1][-1]])

    def resid(w):
        return _displacement_at_rest(hysteresis, ts, w) - target

    if np.all(hi_b > lo_b):
        import scipy.optimize

        res = scipy.optimize.least_squares(resid, np.clip(v, lo_b + 1e-12, hi_b - 1e-12), bounds=(lo_b, hi_b),
                                           diff_step=1e-4, xtol=1e-10)
        if np.sum(res.fun ** 2) < np.sum((rem - target) ** 2):
            v, rem = res.x, res.fun + target
    tol = np.maximum(4 * noise, 0.01 + 0.02 * np.abs(target))
    resid = np.abs(rem - target)
    if np.any(resid > tol):
        return InitialState(v, rem, measured, k, False,
                            "the displacement at rest (" + " / ".join(f"{x:+.3g}" for x in measured)
                            + " um) is not a remanent state of the model (closest " + " / ".join(
                                f"{x:+.3g}" for x in rem) + " um: in contact, a sensor offset, or outside the "
                            "calibrated range?): the estimate starts from that closest state", at_rest=True)
    return InitialState(v, rem, measured, k, True, None, at_rest=True)


def search_range(hysteresis: dict, voltage_range=None) -> list[tuple[float, float]]:
    """[(lo, hi) of Uy, (lo, hi) of Uz] [V]: the earlier excursions searched, the calibrated
    ``voltage_range`` ({"Uy": (lo, hi), ...}, a model's) where given, else the range the operators
    describe (thresholds, edges), each extended to contain 0: a state that no voltage in that range
    could have produced is not physical."""
    out = []
    for j, name in enumerate(("Uy", "Uz")):
        if voltage_range and name in voltage_range:
            lo, hi = (float(x) for x in voltage_range[name])
        else:
            lo, hi = _operator_range(hysteresis, j)
        out.append((min(lo, 0.0), max(hi, 0.0)))
    return out


def _operator_range(hysteresis, j) -> tuple[float, float]:
    lo, hi = 0.0, 0.0
    for key in TRANSFERS:
        if input_index(key) != j:
            continue
        p = hysteresis[key]
        if hasattr(p, "edges"):
            lo, hi = min(lo, float(p.edges[0])), max(hi, float(p.edges[-1]))
        else:
            a = float(np.max(p.thresholds)) * 2.0
            lo, hi = min(lo, -a), max(hi, a)
    return lo, hi


def _displacement_at_rest(hysteresis, ts, v) -> np.ndarray:
    out = np.zeros(2)
    for key in TRANSFERS:
        out[output_index(key)] += _remanence(hysteresis[key], ts, float(v[input_index(key)]))
    return out


def _remanence(params, ts, v) -> float:
    op = start_operator(params, ts, v, 0.0)
    return float(op.run(np.zeros(1))[0])


def excursion_input(v, sample_time: float, hysteresis: dict | None = None) -> np.ndarray:
    """(M, 2) [V]: the excursion 0 -> v_j -> 0 on each input (raised-cosine ramps of _RAMP_S) and the
    hold that lets the dynamics and the creep settle (the longest creep time constant of
    ``hysteresis`` times _SETTLE_CREEP, at least _SETTLE_S)."""
    ts = float(sample_time)
    tau = 0.0
    for p in (hysteresis or {}).values():
        cr = getattr(p, "creep", None)
        if cr is not None:
            tau = max(tau, float(np.max(cr.time_constants)))
    settle = min(_SETTLE_MAX_S, max(_SETTLE_S, _SETTLE_CREEP * tau))
    nr = max(int(round(_RAMP_S / ts)), 2)
    ramp = 0.5 * (1 - np.cos(np.pi * np.arange(1, nr + 1) / nr))
    shape = np.r_[ramp, 1.0 - ramp, np.zeros(int(round(settle / ts)))]
    v = np.asarray(v, float).reshape(2)
    return np.column_stack([v[0] * shape, v[1] * shape])


def settle_samples(observer, tol: float = 1e-7) -> int:
    """Samples at rest after which the transient of the observer's state (its designed, stable Ao) has
    decayed to ``tol`` of its start: the settling of :func:`start_core` (and of the exported header's
    ``kSettleSamples``); at most _SETTLE_MAX_S."""
    Ao = np.asarray(observer.Ao, float)
    cap = int(round(_SETTLE_MAX_S / float(observer.Ts)))
    rho = float(np.max(np.abs(np.linalg.eigvals(Ao)))) if Ao.size else 0.0
    if not rho < 1.0:
        return cap
    if rho == 0.0:
        return 1
    return int(min(cap, max(1, math.ceil(math.log(tol) / math.log(rho)))))


def rest_target(measured, compliance, initial_force) -> np.ndarray:
    """The remanent displacement [um] to explain: the displacement measured at rest (2,) plus what a
    known contact force ``initial_force`` (2,) [mN] takes away at DC (delta_i = sum_j Gamma_ij -
    s_ij F_j, D with unit DC gain; ``compliance`` the 2 x 2 s_ij [um/mN], rows y, z)."""
    f = np.asarray(initial_force, float).reshape(2)
    if not np.all(np.isfinite(f)):
        raise PiezoUIOError(f"initial force: expected two finite values [mN], got {initial_force!r}")
    s = np.asarray(compliance, float).reshape(2, 2)
    return np.asarray(measured, float) + s @ f


def start_core(core, v, observer, rest=None) -> None:
    """Start a compiled observer (``_core`` observer object) from the state of an earlier excursion
    ``v`` (2,) [V] at rest, settled (:func:`settle_samples`) on ``rest`` (2,) [um], the displacement
    measured at rest (None: the state's own remanent displacement)."""
    v = np.asarray(v, float).reshape(2)
    y, z = (float("nan"), float("nan")) if rest is None else (float(rest[0]), float(rest[1]))
    try:
        core.start_at_rest(float(v[0]), float(v[1]), settle_samples(observer), y, z)
    except ValueError as exc:
        raise PiezoUIOError(f"initial state: {exc}") from None
