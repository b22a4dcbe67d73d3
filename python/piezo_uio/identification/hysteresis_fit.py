"""Identification of the hysteresis front end Gamma_ij: every class, chosen by held-out error
(public ``piezo_uio.fit_hysteresis``).

A voltage / displacement pair is enough (``fit_hysteresis(u, y, sample_time)``);
:func:`piezo_uio.identification.identify.identify_from_chunks` calls it for each transfer ij on the
quasi-static log of input j (``--quasistatic-j``) with the identified D_ij (unit DC gain) and the direct
compliance s_ii:

* **classes** (docs/hysteresis.md): ``pi`` (classical PI, n hysterons, thresholds r_k = A (k / n)^1.55, A the
  largest |u|), ``api`` (the PI plus a_2 u^2 + a_3 u^3 + a_4 u^4), ``everett`` (continuous Preisach:
  N x N cells of uniform density on the calibrated voltage range, N (N + 1) / 2 cell masses plus the
  linear term a_1 u), ``preisach`` (the discrete relays on the same kind of grid; not in the default
  search: its output is a staircase, everett's is not), each without and with ``creep`` (three modes,
  time constants fixed on the log grid :data:`CREEP_TAUS`, gains fitted in [0, CREEP_MAX_GAIN]).
  Default search :data:`DEFAULT_CLASSES`; sizes :data:`PI_SIZES`, :data:`API_SIZES`,
  :data:`EVERETT_SIZES`, :data:`PREISACH_SIZES`.
* **fit**: every regressor column (play outputs, polynomial terms, relay states minus their
  demagnetised state) is computed over the whole log from the log's **initial state** (below), passed
  through D_ij when it is given (:func:`dynamics_filter`: the exact ZOH of the runtime's realisation,
  as the plant applies it) and decimated to at most :data:`MAX_FIT_ROWS` rows; then bounded linear
  least squares (:mod:`piezo_uio.identification.bounded_lsq`): PI weights and Preisach / everett cell
  weights of the transfer's sign (the sign of the least-squares gain of y on u), polynomial and linear
  terms free; a **displacement offset** (reported, not part of the model) only for a log that does not
  start at rest: at rest, the sensor's zero is the demagnetised displacement and the rest level is
  explained by the initial state (a free offset trades off against it and biases the model), never
  taken for the loop's centre; the Preisach weights with a ridge penalty
  (:data:`PREISACH_RIDGE` times the mean squared column norm, on scaled columns). Creep (bilinear: g
  = h + sum c_m Z_m[h]) by alternating: the creep columns D[Z_m[h]] = Z_m[D[h]] of the previous h (on
  the decimated rows, from their fixed point), then (weights, c) jointly, three times; creep gains in
  [0, CREEP_MAX_GAIN]. Only the excitation enters: the rows after the rest and away from voltage steps
  (:data:`STEP_EXCLUDE_S` after a one-sample jump well above the log's typical change).
* **initial state**: a stack is never demagnetised at the start of a log; the state is an earlier
  excursion v [V] the log does not contain (:mod:`piezo_uio.hysteresis.initial_state`), chosen by
  the error on the excitation and, as much, on the rest before it (where the remanent displacement
  shows): first with an asymmetric PI shared by every candidate, then again with the chosen model
  (and that model refitted). ``initial_state="demagnetised"`` or a voltage fixes it instead.
* **held-out selection**: the excitation is cut at its turning points (monotone runs of u after the
  rest; held steps belong to the run they end); every third run, from the second, is held out of the
  fit (every second when that is less than a quarter of the excitation samples). Every candidate is
  scored on the model it returns (its operator run over the log from the initial state, through D:
  the runtime's compiled operator, :func:`piezo_uio.hysteresis.initial_state.gamma_rows`),
  on the held-out excitation rows; with a compliance s_ii the table also gives the error in mN (error
  in um / s_ii: at null force that is the force error no observer can remove). The smallest held-out
  RMS wins; a larger candidate must beat a smaller one by 2 %; a candidate with a creep gain on its
  bound (the fit absorbing a lag, not creep) is refused, with the reason in the table, unless it wins
  on every held-out run and by 5 % overall. The winner is refitted on all excitation rows. The table
  of every candidate is returned for the report; the reported RMS is over the excitation rows.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.optimize
import scipy.signal

from piezo_uio.errors import PiezoUIOError
from piezo_uio.hysteresis.initial_state import at_rest_filter, excursion, gamma_from, gamma_rows, settle_samples
from piezo_uio.identification.excitation import MIN_REST_SAMPLES
from piezo_uio.identification.hysteresis_columns import (
    CREEP_MAX_GAIN,
    CREEP_TAUS,
    Columns,
    fit_class,
    pi_thresholds,
)
from piezo_uio.identification.start_prediction import StartPrediction
from piezo_uio.model.realization import discretize_transfer

__all__ = ["CLASSES", "DEFAULT_CLASSES", "CREEP_TAUS", "PI_SIZES", "API_SIZES", "PREISACH_SIZES", "EVERETT_SIZES",
           "DEFAULT_PI_SIZE", "HysteresisFit", "fit_hysteresis", "parse_classes", "rest_samples", "heldout_mask",
           "pi_thresholds", "dynamics_filter", "format_class_table"]

CLASSES = ("pi", "pi+creep", "api", "api+creep", "preisach", "preisach+creep", "everett", "everett+creep")
#: what identify tries by default: the discrete Preisach is left out (the everett cells are the same
#: grid without its staircase, and cost the same); --hysteresis preisach+* asks for it
DEFAULT_CLASSES = ("pi", "pi+creep", "api", "api+creep", "everett", "everett+creep")
PI_SIZES = (10, 15, 20)
API_SIZES = (10, 15)
PREISACH_SIZES = (16, 24)
EVERETT_SIZES = (16, 24)
STEP_EXCLUDE_S = 0.03  #: [s] after a voltage step: left out of fit and validation (dynamics, not Gamma)
MAX_FIT_ROWS = 25_000
MIN_RUNS_SELECT = 6  #: monotone runs of the voltage needed for a held-out selection
DEFAULT_PI_SIZE = 15  #: hysterons of a classical PI when the log allows no selection
_PREFER_SMALLER = 0.02
_BOUND_MARGIN = 0.05  #: a candidate with a creep gain on its bound must win by this much
_REFINE_ROUNDS = 2  #: searches of the initial state with the chosen model, each followed by its refit
_EXCURSION_GRID = 17  #: earlier excursions tried over the voltage range before the scalar search


def parse_classes(spec) -> tuple[str, ...]:
    """'auto' / None -> DEFAULT_CLASSES; else a comma list of CLASSES names ('pi', 'preisach+creep', ...),
    or 'KIND+*' for both variants."""
    if spec is None or spec == "auto":
        return DEFAULT_CLASSES
    items = [s.strip() for s in (spec.split(",") if isinstance(spec, str) else spec) if s.strip()]
    out = []
    for s in items:
        names = [s[:-2], s[:-2] + "+creep"] if s.endswith("+*") else [s]
        for n in names:
            if n not in CLASSES:
                raise PiezoUIOError(f"--hysteresis: unknown class {n!r} (expected 'auto' or a comma list of "
                                    f"{', '.join(CLASSES)}; KIND+* for both)")
            if n not in out:
                out.append(n)
    if not out:
        raise PiezoUIOError("--hysteresis: no class given")
    return tuple(out)


def dynamics_filter(num, den, sample_time: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) for scipy.signal.lfilter: D = num / den (unit DC gain) discretised by the exact ZOH of the
    runtime's realisation (:func:`piezo_uio.model.realization.discretize_transfer`)."""
    ad, bd, c = discretize_transfer(num, den, sample_time)
    b, a = scipy.signal.ss2tf(ad, bd, c, np.zeros((1, 1)))
    return np.asarray(b).reshape(-1), a


def rest_samples(u, tol: float = 1e-9) -> int:
    """Number of leading samples with |u| <= tol (the log's rest before the excitation)."""
    u = np.asarray(u, float)
    moving = np.flatnonzero(np.abs(u) > tol)
    return int(u.size if moving.size == 0 else moving[0])


def heldout_mask(u, every: int = 3, first: int = 1) -> np.ndarray:
    """(N,) bool: True on the held-out samples: every ``every``-th monotone run of u (cut at the
    turning points; held values belong to the run they end), from run ``first``."""
    return (_runs(u) % every) == first


def _runs(u) -> np.ndarray:
    """(N,) int: the index of the monotone run of u each sample belongs to."""
    u = np.asarray(u, float)
    if u.size < 2:
        return np.zeros(u.size, int)
    sgn = np.sign(np.diff(u))
    # forward-fill the direction over held samples, then cut where it changes
    idx = np.maximum.accumulate(np.where(sgn != 0, np.arange(sgn.size), -1))
    d = np.where(idx >= 0, sgn[np.maximum(idx, 0)], 0.0)
    return np.r_[0, np.cumsum(np.r_[0, (np.diff(d) != 0).astype(int)])]


@dataclass
class HysteresisFit:
    """The chosen operator of one transfer, its initial state and the candidates' table.

    params: the parameter object (piezo_uio.hysteresis), relative to the demagnetised state like every
    model; name ("everett+creep"), size (cells or hysterons); excursion [V]: the earlier excursion whose
    state the log starts in (:mod:`piezo_uio.hysteresis.initial_state`; 0 = demagnetised);
    remanent [um]: Gamma at the log's first voltage in that state (the remanent displacement at rest);
    offset [um]: the displacement sensor's zero, fitted (not part of the model); sign; rms [um] over the
    excitation rows (after the rest, away from voltage steps) of :meth:`predict`; range [um] of y there;
    table: list of dicts (every candidate); at_rest: the log started at rest.
    """

    params: Any
    name: str
    size: int
    offset: float
    sign: int
    rms: float
    range: float
    table: list
    at_rest: bool
    excursion: float = 0.0
    remanent: float = 0.0
    info: dict = field(default_factory=dict)

    @property
    def rms_pct(self) -> float:
        return 100.0 * self.rms / self.range if self.range > 0 else float("nan")

    @property
    def thresholds(self):
        return getattr(self.params, "thresholds", getattr(self.params, "edges", None))

    @property
    def weights(self):
        return self.params.weights

    def gamma(self, u) -> np.ndarray:
        """Gamma(u) (N,) [um] from the fitted initial state (no dynamics, no offset)."""
        return gamma_from(self.params, self.info["sample_time"], _vector(u, "u", "predict"), self.excursion)

    def predict(self, u) -> np.ndarray:
        """The displacement (N,) [um] over the log of voltages u: D[Gamma(u)] + offset, Gamma from the
        fitted initial state, D (when the fit had one) at rest before the first sample."""
        f = self.info.get("filter") or at_rest_filter(None, None)
        return f(self.gamma(u)) + self.offset

    def error(self, u, y, mask=None) -> dict:
        """{"rms", "max", "range", "rms_pct"}: the error [um] of :meth:`predict` against y on ``mask``
        (default every sample), RMS also in % of the range of y there."""
        y = _vector(y, "y", "error")
        e = self.predict(u) - y
        m = np.ones(y.size, bool) if mask is None else np.asarray(mask, bool).reshape(-1)
        if m.shape != y.shape or not m.any():
            raise PiezoUIOError("error: mask must be (N,) bool with at least one True")
        rng = float(np.ptp(y[m]))
        rms = float(np.sqrt(np.mean(e[m] ** 2)))
        return {"rms": rms, "max": float(np.max(np.abs(e[m]))), "range": rng,
                "rms_pct": 100.0 * rms / rng if rng > 0 else float("nan")}


def _vector(x, name, where) -> np.ndarray:
    x = np.asarray(x, float)
    if x.ndim != 1:
        raise PiezoUIOError(f"{where}: {name} must be a 1-D array, got shape {x.shape}")
    return x


# --------------------------------------------------------------------------------------------------


def _after_steps(u, Ts: float) -> np.ndarray:
    """(N,) bool: the samples within STEP_EXCLUDE_S after a voltage step: a one-sample change of more
    than 2 % of the largest |u| and more than 3 times the median change of the moving samples (a
    coarsely sampled sine changes by similar amounts from sample to sample: it has no steps)."""
    du = np.abs(np.diff(u))
    moving = du[du > 0]
    typical = float(np.median(moving)) if moving.size else 0.0
    jump = np.flatnonzero((du > 0.02 * max(float(np.max(np.abs(u))), 1e-12)) & (du > 3.0 * typical)) + 1
    out = np.zeros(u.size, bool)
    n = int(round(STEP_EXCLUDE_S / Ts))
    for k in jump:
        out[k:k + n] = True
    return out


def _decimation(n: int) -> int:
    return max(1, int(math.ceil(n / MAX_FIT_ROWS)))


def _sizes(kind):
    return {"pi": PI_SIZES, "api": API_SIZES, "preisach": PREISACH_SIZES, "everett": EVERETT_SIZES}[kind]


def _checked_inputs(u, y, sample_time, compliance, where):
    u = np.asarray(u, float)
    y = np.asarray(y, float)
    if u.ndim != 1 or u.shape != y.shape or u.size < 100:
        raise PiezoUIOError(f"{where}: u and y must be 1-D arrays of one length >= 100, got shapes {u.shape} "
                            f"and {y.shape}")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise PiezoUIOError(f"{where}: u and y must be finite (non-finite samples in the quasi-static log)")
    try:
        ts = float(sample_time)
    except (TypeError, ValueError):
        raise PiezoUIOError(f"{where}: sample_time must be a number of seconds, got {sample_time!r}") from None
    if not (ts > 0 and math.isfinite(ts)):
        raise PiezoUIOError(f"{where}: sample_time must be > 0 s, got {sample_time!r}")
    if compliance is not None and not (float(compliance) > 0 and math.isfinite(float(compliance))):
        raise PiezoUIOError(f"{where}: the direct compliance {compliance!r} must be > 0 um/mN (the error scale)")
    return u, y, ts


def _dynamics(dynamics, ts, where):
    """(dyn for _Columns, the filter of the returned model's prediction) for ``dynamics``: None (D = 1),
    (num, den) of a unit-DC-gain D, or a callable linear filter of a whole signal."""
    if dynamics is None:
        return None, at_rest_filter(None, None)
    if callable(dynamics):
        return dynamics, dynamics
    try:
        num, den = dynamics
        b, a = dynamics_filter(num, den, ts)
    except (TypeError, ValueError) as exc:
        raise PiezoUIOError(f"{where}: dynamics must be None, (num, den) of D(s) or a callable ({exc})") from None
    return (b, a), at_rest_filter(b, a)


def _prefix(u0, v, hold):
    return np.r_[excursion(u0, v), np.full(hold, u0)]


def _estimate_excursion(u, yr, ts, dyn, hold, rows, fit_rows, rest_rows, sign, offset_col):
    """The earlier excursion v [V] whose state explains the log best: an asymmetric PI of DEFAULT_PI_SIZE
    hysterons (cheap, and it has the asymmetry a classical PI lacks) fitted from each candidate state (a grid over the log's voltage range, then a bounded
    scalar search), scored on the fitted rows and, as much, on the rows at rest before the excitation
    (where the remanent displacement shows)."""
    base = Columns(u, _prefix(float(u[0]), 0.0, hold), dyn, ts, rows)  # (the demagnetised start)
    base.pi(DEFAULT_PI_SIZE)  # computed in full once: every other start computes the head of the log only
    base.poly()

    def cost(v):
        cols = Columns(u, _prefix(float(u[0]), v, hold), dyn, ts, rows, reference=base)
        _, _, pred = fit_class(cols, yr, "api", DEFAULT_PI_SIZE, False, sign, fit_rows, offset_col, ts)
        e = pred - yr
        c = float(np.mean(e[fit_rows] ** 2))
        return c + (float(np.mean(e[rest_rows] ** 2)) if rest_rows.any() else 0.0)

    return _search_excursion(cost, u), base


def _search_excursion(cost, u) -> float:
    """The excursion v in the voltage range of u (and 0) with the smallest ``cost(v)``: a grid of
    _EXCURSION_GRID voltages, then a bounded scalar search between the best one's neighbours."""
    lo, hi = min(float(np.min(u)), 0.0), max(float(np.max(u)), 0.0)
    grid = np.unique(np.r_[np.linspace(lo, hi, _EXCURSION_GRID), 0.0])
    costs = np.array([cost(v) for v in grid])
    k = int(np.argmin(costs))
    a, b = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    if b > a:
        res = scipy.optimize.minimize_scalar(cost, bounds=(a, b), method="bounded",
                                             options={"xatol": 1e-3 * (hi - lo)})
        if res.fun < costs[k]:
            return float(res.x)
    return float(grid[k])


def _creep_on_bound(params) -> list:
    cr = getattr(params, "creep", None)
    if cr is None:
        return []
    return [float(t) for t, g in zip(cr.time_constants, cr.gains) if g >= CREEP_MAX_GAIN * (1 - 1e-6)]


def fit_hysteresis(u, y, sample_time: float, classes=None, *, dynamics=None, compliance: float | None = None,
                   sizes: dict | None = None, initial_state="estimate", fit_offset="auto", mask=None,
                   sign=None, thresholds=None, where: str = "fit_hysteresis") -> HysteresisFit:
    """Fit every hysteresis class of ``classes`` (and size) to a voltage / displacement log, choose by
    held-out error, and return the fit with its initial state.

    u, y (N,): the voltage [V] and the displacement [um] of one transfer, full rate; sample_time [s].
    classes: None / "auto" (DEFAULT_CLASSES) or names of CLASSES (a comma string or a sequence).
    dynamics: None (y = Gamma(u)), (num, den) of D(s) with unit DC gain (y = D[Gamma(u)]), or a callable
    linear filter of a whole signal. compliance: s_ii [um/mN]: the table then also gives the errors in
    mN (um / s_ii: at null force, the force error no observer can remove). sizes: {kind: (sizes...)}.
    initial_state: "estimate" (default: the earlier excursion that explains the log,
    :mod:`piezo_uio.hysteresis.initial_state`), "demagnetised", or an excursion voltage [V].
    fit_offset: fit a displacement offset (not part of the model): "auto" (default) only for a log that
    does not start at rest; a log at rest has its sensor zero at the demagnetised displacement (the
    convention the observer uses too: its reading at rest is the remanence), so the rest level is
    explained by the initial state, and a free offset would trade off against it. mask (N,) bool:
    the samples that may enter the fit (default all). sign: +1 / -1 forces the weights' sign (default:
    the sign of the least-squares gain of y on u). thresholds: a classical PI's thresholds (pi / api;
    default r_k = A (k / n)^1.55).

    Returns a :class:`HysteresisFit`; ``fit.predict(u)`` is the displacement over the same log from the
    fitted initial state.
    """
    where = where or "fit_hysteresis"
    u, y, ts = _checked_inputs(u, y, sample_time, compliance, where)
    classes = parse_classes(classes)
    dyn, model_filter = _dynamics(dynamics, ts, where)
    if initial_state not in ("estimate", "demagnetised"):
        try:
            v_given = float(initial_state)
        except (TypeError, ValueError):
            raise PiezoUIOError(f"{where}: initial_state must be 'estimate', 'demagnetised' or a voltage, got "
                                f"{initial_state!r}") from None
        if not math.isfinite(v_given):
            raise PiezoUIOError(f"{where}: initial_state must be finite, got {initial_state!r}")
    if mask is not None:
        mask = np.asarray(mask, bool).reshape(-1)
        if mask.shape != u.shape:
            raise PiezoUIOError(f"{where}: mask must be (N,) bool like u, got shape {mask.shape}")
    if not (isinstance(fit_offset, bool) or fit_offset == "auto"):
        raise PiezoUIOError(f"{where}: fit_offset must be 'auto', True or False, got {fit_offset!r}")
    if sign not in (None, "auto", 1, -1):
        raise PiezoUIOError(f"{where}: sign must be None, 'auto', 1 or -1, got {sign!r}")
    if not np.any(u != u[0]):
        raise PiezoUIOError(f"{where}: the voltage u is constant (nothing to fit)")
    hold = settle_samples(dyn[1]) if isinstance(dyn, tuple) else 0
    rows = np.arange(0, u.size, _decimation(u.size))
    nrest = rest_samples(u)
    at_rest = nrest >= MIN_REST_SAMPLES
    n0 = nrest if at_rest else 0
    quiet = ~_after_steps(u, ts)
    if not at_rest:  # the dynamics' state at the first sample is unknown: its first STEP_EXCLUDE_S left out
        quiet[:int(round(STEP_EXCLUDE_S / ts))] = False
    exc_full = (np.arange(u.size) >= n0) & quiet
    if mask is not None:
        exc_full &= mask
    runs = np.r_[np.full(n0, -1), _runs(u[n0:])]
    nruns = int(runs[-1]) + 1
    sizes_given = sizes
    sizes = {**{k: _sizes(k) for k in ("pi", "api", "preisach", "everett")}, **(sizes or {})}
    if nruns < MIN_RUNS_SELECT:
        # a single period of a sine: nothing can be held out without losing a branch of the loop; a
        # classical PI of DEFAULT_PI_SIZE hysterons, or the first class / size asked for
        if nruns < 2:
            raise PiezoUIOError(f"{where}: the voltage has no turning point (at least one up and one down "
                                "run are needed)")
        first = classes[0] if tuple(classes) not in (CLASSES, DEFAULT_CLASSES) else "pi"
        kind = first.split("+")[0]
        size = (sizes[kind][0] if kind != "pi" or "pi" in (sizes_given or {}) else DEFAULT_PI_SIZE)
        classes, sizes = (first,), {**sizes, kind: (size,)}
        selection = (f"none: {nruns} monotone runs of the voltage (< {MIN_RUNS_SELECT}: nothing can be held out); "
                     f"{first} {size}, fitted on every sample (use a decaying sine to choose the class)")
        held_full = exc_full.copy()
        fit_full = exc_full.copy()
    else:
        every = 3
        held_full = exc_full & (runs % every == 1)
        if held_full.sum() < 0.25 * exc_full.sum():  # runs of unequal length: every other run
            every = 2
            held_full = exc_full & (runs % every == 1)
        fit_full = exc_full & ~held_full
        selection = (f"held-out: every {'third' if every == 3 else 'second'} of the {nruns} monotone runs of "
                     f"the voltage after the rest ({100 * held_full.sum() / max(exc_full.sum(), 1):.0f} % of the "
                     "excitation samples)")
    held, fit_rows, exc = held_full[rows], fit_full[rows], exc_full[rows]
    run_rows = runs[rows]
    held_runs = [int(q) for q in np.unique(run_rows[held])]
    rest_rows = rows < n0
    if held.sum() < 10 or fit_rows.sum() < 50:
        raise PiezoUIOError(f"{where}: too few samples away from the voltage steps to fit Gamma "
                            f"({int(fit_rows.sum())} fitted, {int(held.sum())} held out at the fit's rows)")
    yr = y[rows]
    if fit_offset == "auto":
        fit_offset = not at_rest
    offset_col = np.ones(rows.size) if fit_offset else None
    if sign in (None, "auto"):
        # the transfer's sign: least-squares gain of y on u over the excitation (both centred)
        du = u[rows][exc] - np.mean(u[rows][exc])
        sign = 1 if float(du @ (yr[exc] - np.mean(yr[exc]))) >= 0 else -1
    seconds = {}
    t0 = time.perf_counter()
    base = None
    if initial_state == "estimate":
        v, base = _estimate_excursion(u, yr, ts, dyn, hold, rows, fit_rows, rest_rows, sign, offset_col)
        seconds["initial state"] = time.perf_counter() - t0
    else:
        v = 0.0 if initial_state == "demagnetised" else v_given
    cols = Columns(u, _prefix(float(u[0]), v, hold), dyn, ts, rows, thresholds, reference=base)
    scale = compliance if compliance is not None else None

    def model_rows(params, w):
        """The model's displacement at the rows from the state of the excursion w (D[Gamma], no offset)."""
        if callable(dyn):
            return model_filter(gamma_from(params, ts, u, w))[rows]
        return gamma_rows(params, ts, u, w, dyn, rows)

    def model_error(params, off):
        return model_rows(params, v) + off - yr

    table = []
    for name in classes:
        kind, creep = name.split("+")[0], name.endswith("+creep")
        for n in sizes[kind]:
            t0 = time.perf_counter()
            params, off, _ = fit_class(cols, yr, kind, int(n), creep, sign, fit_rows, offset_col, ts)
            # scored on the model returned (its operator run over the log), not on the last least squares
            e = model_error(params, off)
            row = {"class": name, "size": int(n), "parameters": int(params.size + (3 if creep else 0)),
                   "fit_rms_um": float(np.sqrt(np.mean(e[fit_rows] ** 2))),
                   "heldout_rms_um": float(np.sqrt(np.mean(e[held] ** 2))),
                   "heldout_max_um": float(np.max(np.abs(e[held]))),
                   "heldout_runs_um": [float(np.sqrt(np.mean(e[held & (run_rows == q)] ** 2))) for q in held_runs]}
            row["heldout_rms_mN"] = row["heldout_rms_um"] / scale if scale else None
            row["heldout_max_mN"] = row["heldout_max_um"] / scale if scale else None
            bound = _creep_on_bound(params)
            if bound:
                row["creep_on_bound_s"] = bound
            table.append(row)
            seconds[f"{name} {int(n)}"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    chosen = _choose(table)
    for row in table:
        row["chosen"] = row is chosen
    kind, creep = chosen["class"].split("+")[0], chosen["class"].endswith("+creep")
    params, off, _ = fit_class(cols, yr, kind, chosen["size"], creep, sign, exc, offset_col, ts)
    if initial_state == "estimate":
        # the initial state again, now for the chosen model (the PI's was shared by every candidate)
        # (the model's prediction from each state on the head of the log only: StartPrediction)
        predict = [None]

        def cost(w):
            p = predict[0](w) if predict[0] is not None else model_rows(params, w)
            e = p + off - yr
            return float(np.mean(e[exc] ** 2)) + (float(np.mean(e[rest_rows] ** 2)) if rest_rows.any() else 0.0)

        for _ in range(_REFINE_ROUNDS):
            if not callable(dyn):
                predict[0] = StartPrediction(params, ts, u, dyn, rows, w_ref=v)
            w = _search_excursion(cost, u)
            if not (w != v and cost(w) < cost(v)):
                break
            v = w
            cols, before = Columns(u, _prefix(float(u[0]), v, hold), dyn, ts, rows, thresholds, reference=cols), cols
            params, off, _ = fit_class(cols, yr, kind, chosen["size"], creep, sign, exc, offset_col, ts,
                                       reference=before)
    e = model_error(params, off)[exc]
    g0 = float(gamma_from(params, ts, u[:1], v)[0])
    return HysteresisFit(params=params, name=chosen["class"], size=chosen["size"], offset=off, sign=sign,
                         rms=float(np.sqrt(np.mean(e ** 2))), range=float(np.ptp(yr[exc])), table=table,
                         at_rest=at_rest, excursion=v, remanent=g0,
                         info={"sample_time": ts, "rest_samples": nrest, "decimation": cols.step,
                               "selection": selection, "filter": model_filter,
                               "heldout_fraction": float(held.sum() / max(exc.sum(), 1)),
                               "compliance": compliance, "initial_state": initial_state, "u0": float(u[0]),
                               "fitted_samples": int(exc_full.sum()),
                               "seconds": {**seconds, "choice, initial state again, refit": time.perf_counter() - t0}})


def _choose(table) -> dict:
    """The candidate with the smallest held-out RMS; a larger one must beat a smaller by
    _PREFER_SMALLER. A creep mode on its gain bound (the fit absorbing a lag or a drift, not creep) is
    refused unless its candidate wins on the held-out data: lower RMS than the best candidate without
    one on every held-out run, and by _BOUND_MARGIN over them all."""
    plain = [r for r in table if "creep_on_bound_s" not in r]
    ref = min(plain, key=lambda r: r["heldout_rms_um"]) if plain else None
    best = None
    for row in table:
        score = row["heldout_rms_um"]
        if "creep_on_bound_s" in row and ref is not None:
            runs_won = all(a < b for a, b in zip(row["heldout_runs_um"], ref["heldout_runs_um"]))
            if not (runs_won and score < ref["heldout_rms_um"] * (1 - _BOUND_MARGIN)):
                row["refused"] = (f"creep gain on its bound {CREEP_MAX_GAIN:g} (mode {row['creep_on_bound_s']} s) "
                                  f"and no win on every held-out run over {ref['class']} {ref['size']}")
                continue
        if best is None or score < best[0] * (1 - _PREFER_SMALLER) or (
                score < best[0] and row["parameters"] <= best[1]["parameters"]):
            best = (score, row)
    return best[1]


def format_class_table(tables: dict, best_only: bool = False) -> list[str]:
    """Lines of the class table of the identify report: {key: table} -> text. ``best_only``: per class
    the size with the smallest held-out error, and the chosen row (every size stays in the report)."""
    lines = ["Gamma: every class on the held-out part of the quasi-static logs (excitation samples; error in um, "
             "and in mN = um / direct compliance; * = chosen, x = refused"
             + ("; per class its best size" if best_only else "") + "):"]
    lines.append("  key  class            size  params   fit RMS um  held-out RMS um  RMS mN   max mN")

    def mn(x):
        return f"{x:7.4f}" if x is not None else "      -"

    for key, table in tables.items():
        rows = table
        if best_only:
            best: dict[str, dict] = {}
            for r in table:
                b = best.get(r["class"])
                if b is None or r.get("chosen") or (not b.get("chosen") and r["heldout_rms_um"] < b["heldout_rms_um"]):
                    best[r["class"]] = r
            rows = [r for r in table if best.get(r["class"]) is r]
        for r in rows:
            mark = "*" if r.get("chosen") else ("x" if r.get("refused") else "")
            lines.append(f"  {key}   {r['class']:15s} {r['size']:5d} {r['parameters']:7d}   {r['fit_rms_um']:10.4f}"
                         f"  {r['heldout_rms_um']:15.4f}  {mn(r['heldout_rms_mN'])}  {mn(r['heldout_max_mN'])} {mark}"
                         + (f"  ({r['refused']})" if r.get("refused") else ""))
    return lines
