"""Identification of the hysteresis front end Gamma_ij: every class, chosen by held-out error in mN.

Called by :func:`piezo_uio.identification.identify.identify_from_chunks` for each transfer ij on the
quasi-static log of input j (``--sine-j``), with the identified D_ij (unit DC gain) and the direct
compliance s_ii:

* **classes** (docs/hysteresis.md): ``pi`` (classical PI, n hysterons, thresholds r_k = A k / n, A the
  largest |u|), ``api`` (the PI plus a_2 u^2 + a_3 u^3 + a_4 u^4), ``everett`` (continuous Preisach:
  N x N cells of uniform density on the calibrated voltage range, N (N + 1) / 2 cell masses plus the
  linear term a_1 u), ``preisach`` (the discrete relays on the same kind of grid; not in the default
  search: its output is a staircase, everett's is not), each without and with ``creep`` (three modes,
  time constants fixed on the log grid :data:`CREEP_TAUS`, gains fitted in [0, CREEP_MAX_GAIN]).
  Default search :data:`DEFAULT_CLASSES`; sizes :data:`PI_SIZES`, :data:`API_SIZES`,
  :data:`EVERETT_SIZES`, :data:`PREISACH_SIZES`.
* **fit**: every regressor column (play outputs, polynomial terms, relay states minus their initial
  state) is computed from rest over the whole log, passed through D_ij (:func:`dynamics_filter`: the
  exact ZOH of the runtime's realisation, as the plant applies it) and decimated to at most
  :data:`MAX_FIT_ROWS` rows; then bounded linear least squares (NNLS with sign splitting on the Cholesky
  factor of the Gram matrix; BVLS when a finite bound is active): PI weights and Preisach / everett cell
  weights of the transfer's sign (the sign of the least-squares gain of y on u), polynomial and linear
  terms free; the Preisach weights with a ridge penalty (:data:`PREISACH_RIDGE` times the mean squared
  column norm, on scaled columns), which keeps the relays that the log barely switches near 0. Creep
  (bilinear: g = h + sum c_m Z_m[h]) by alternating: the creep columns D[Z_m[h]] = Z_m[D[h]] of the
  previous h (on the decimated rows), then (weights, c) jointly, three times; creep gains in [0,
  CREEP_MAX_GAIN] (creep follows the step).
* **held-out selection**: the log is cut at its turning points (monotone runs of u; held steps belong
  to the run they end); every 4th run, from the 2nd, is held out of the fit. The candidate with the
  smallest held-out RMS error, expressed in mN (error in um / s_ii: at null force that is the force
  error no observer can remove), wins; a larger candidate must beat a smaller one by 2 % to be kept.
  The winner is refitted on all rows. The table of every candidate is returned for the report.
* **offset / initial state**: a log that starts at rest (at least
  :data:`~piezo_uio.identification.excitation.MIN_REST_SAMPLES` samples with
  u = 0 before the excitation) gives the displacement baseline (its mean over those samples,
  subtracted) and the operators start from their rest states (plays at 0, Preisach demagnetised,
  creep modes at 0): exactly the state every model starts from in the plant, the observer and the
  estimate of a log that starts at rest, so nothing is fitted as an offset and nothing is dropped. A
  log that does not start at rest gets a fitted offset (reported, not part of the model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.signal

from piezo_uio.errors import PiezoUIOError
from piezo_uio.hysteresis.everett import everett_cell_columns
from piezo_uio.hysteresis.front_end import build_operator
from piezo_uio.hysteresis.play import play_outputs
from piezo_uio.hysteresis.preisach import preisach_centres, preisach_rows
from piezo_uio.identification.excitation import MIN_REST_SAMPLES
from piezo_uio.model.hysteresis_params import APIParams, CreepParams, EverettParams, PIParams, PreisachParams
from piezo_uio.model.realization import discretize_transfer

__all__ = ["CLASSES", "DEFAULT_CLASSES", "CREEP_TAUS", "PI_SIZES", "API_SIZES", "PREISACH_SIZES", "EVERETT_SIZES",
           "DEFAULT_PI_SIZE", "HysteresisFit", "fit_hysteresis", "parse_classes", "rest_samples", "heldout_mask",
           "pi_thresholds", "dynamics_filter", "format_class_table"]

CLASSES = ("pi", "pi+creep", "api", "api+creep", "preisach", "preisach+creep", "everett", "everett+creep")
#: what identify tries by default: the discrete Preisach is left out (the everett cells are the same
#: grid without its staircase, and cost the same); --hysteresis preisach+* asks for it
DEFAULT_CLASSES = ("pi", "pi+creep", "api", "api+creep", "everett", "everett+creep")
CREEP_TAUS = (0.01, 0.1, 1.0)  #: [s] fixed creep time constants (log grid)
CREEP_MAX_GAIN = 0.25  #: bound of every creep gain
CREEP_MIN_GAIN = 0.0
PI_SIZES = (10, 15, 20)
API_SIZES = (10, 15)
PREISACH_SIZES = (16, 24)
EVERETT_SIZES = (16, 24)
PREISACH_RIDGE = 1e-5  #: ridge on the relay weights (times the mean squared scaled column norm)
PREISACH_SMOOTH = 1e-3  #: penalty on differences of neighbouring cells (same scale)
STEP_EXCLUDE_S = 0.03  #: [s] after a voltage step: left out of fit and validation (dynamics, not Gamma)
API_POWERS = (2, 3, 4)
MAX_FIT_ROWS = 25_000
MIN_RUNS_SELECT = 6  #: monotone runs of the voltage needed for a held-out selection
DEFAULT_PI_SIZE = 15  #: hysterons of a classical PI when the log allows no selection
_PREFER_SMALLER = 0.02
_CREEP_ITERATIONS = 3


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


def pi_thresholds(amplitude: float, n: int) -> np.ndarray:
    """The thresholds of an n-hysteron PI on a log of largest |u| ``amplitude``: r_k = A k / n, k = 0..n-1
    (r_0 = 0 is the linear term; every play is exercised)."""
    return amplitude * np.arange(n) / n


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


def heldout_mask(u, every: int = 4, first: int = 1) -> np.ndarray:
    """(N,) bool: True on the held-out samples: every ``every``-th monotone run of u (cut at the
    turning points; held values belong to the run they end), from run ``first``."""
    return (_runs(u) % every) == first


def _runs(u) -> np.ndarray:
    """(N,) int: the index of the monotone run of u each sample belongs to."""
    u = np.asarray(u, float)
    sgn = np.sign(np.diff(u))
    # forward-fill the direction over held samples, then cut where it changes
    idx = np.maximum.accumulate(np.where(sgn != 0, np.arange(sgn.size), -1))
    d = np.where(idx >= 0, sgn[np.maximum(idx, 0)], 0.0)
    return np.r_[0, np.cumsum(np.r_[0, (np.diff(d) != 0).astype(int)])]


@dataclass
class HysteresisFit:
    """The chosen operator of one transfer and the candidates' table.

    params: the parameter object (piezo_uio.hysteresis); name ("preisach+creep"), size (cells or
    hysterons); offset [um] (0 for a log at rest); baseline [um] (subtracted); sign; rms [um] over all
    fitted rows; range [um]; table: list of dicts (every candidate); at_rest: the log started at rest.
    """

    params: Any
    name: str
    size: int
    offset: float
    baseline: float
    sign: int
    rms: float
    range: float
    table: list
    at_rest: bool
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

    def predict(self, u, include_offset: bool = True, sample_time: float | None = None) -> np.ndarray:
        """Gamma(u) from rest (+ offset + baseline: the measured displacement's level)."""
        g = build_operator(self.params, sample_time or self.info["sample_time"]).run(np.asarray(u, float))
        return g + self.offset + self.baseline if include_offset else g


# --------------------------------------------------------------------------------------------------


def _after_steps(u, Ts: float) -> np.ndarray:
    """(N,) bool: the samples within STEP_EXCLUDE_S after a voltage step (a jump of more than 2 % of
    the largest |u| in one sample)."""
    jump = np.flatnonzero(np.abs(np.diff(u)) > 0.02 * max(float(np.max(np.abs(u))), 1e-12)) + 1
    out = np.zeros(u.size, bool)
    n = int(round(STEP_EXCLUDE_S / Ts))
    for k in jump:
        out[k:k + n] = True
    return out


def _decimation(n: int) -> int:
    return max(1, int(math.ceil(n / MAX_FIT_ROWS)))


class _Columns:
    """Regressor columns of one transfer, D-filtered and decimated (computed once per class/size)."""

    def __init__(self, u, b, a, Ts):
        self.u = u
        self.b, self.a = b, a
        self.Ts = Ts
        self.step = _decimation(u.size)
        self.rows = np.arange(0, u.size, self.step)
        self._cache: dict = {}

    def filt(self, x) -> np.ndarray:
        return scipy.signal.lfilter(self.b, self.a, x)[self.rows]

    def pi(self, n):
        key = ("pi", n)
        if key not in self._cache:
            r = pi_thresholds(float(np.max(np.abs(self.u))), n)
            S = play_outputs(self.u, r)
            self._cache[key] = (r, np.column_stack([self.filt(S[:, i]) for i in range(n)]))
        return self._cache[key]

    def poly(self):
        key = ("poly",)
        if key not in self._cache:
            self._cache[key] = np.column_stack([self.filt(self.u ** p) for p in API_POWERS])
        return self._cache[key]

    def everett(self, N):
        key = ("everett", N)
        if key not in self._cache:
            # the calibrated range exactly (the relays saturate outside it; no centre rule for everett)
            edges = np.linspace(float(np.min(self.u)), float(np.max(self.u)), N + 1)
            cols = np.empty((self.rows.size, N * (N + 1) // 2 + 1))
            cols[:, :-1] = everett_cell_columns(self.u, edges, filt=(self.b, self.a), rows=self.rows)
            cols[:, -1] = self.filt(self.u)
            self._cache[key] = (edges, cols)
        return self._cache[key]

    def preisach(self, N):
        key = ("preisach", N)
        if key not in self._cache:
            lo, hi = float(np.min(self.u)), float(np.max(self.u))
            edges = np.linspace(lo, hi, N + 1)
            c = preisach_centres(edges)
            h = edges[1] - edges[0]
            if np.any(np.abs(c) < 1e-6 * h):  # no centre at 0 (docs/hysteresis.md)
                edges = edges + 0.25 * h
            c = preisach_centres(edges)
            k = preisach_rows(self.u, edges)
            ii, jj = np.tril_indices(N)
            # relay states relative to the demagnetised state R0
            R0 = (c[ii] + c[jj] < 0.0).astype(float)
            cols = np.empty((self.rows.size, ii.size + 1))
            for q in range(ii.size):
                x = (jj[q] < k[:, ii[q]]).astype(float) - R0[q]
                cols[:, q] = self.filt(x) if np.any(x) else 0.0
            cols[:, -1] = self.filt(self.u)
            self._cache[key] = (edges, cols)
        return self._cache[key]


def _penalty_rows(N, ncols, lam_ridge, lam_smooth, m):
    """Rows of the Preisach penalty on the (unscaled) relay weights 0..N(N+1)/2-1: a ridge and the
    differences of every cell with its neighbours (i+1, j) and (i, j+1) of the triangle."""
    ii, jj = np.tril_indices(N)
    index = {(i, j): q for q, (i, j) in enumerate(zip(ii.tolist(), jj.tolist()))}
    rows = []
    nr = ii.size
    ridge = np.zeros((nr, ncols))
    ridge[np.arange(nr), np.arange(nr)] = math.sqrt(lam_ridge * m)
    rows.append(ridge)
    diffs = []
    for (i, j), q in index.items():
        for nb in ((i + 1, j), (i, j + 1)):
            if nb in index:
                diffs.append((q, index[nb]))
    D = np.zeros((len(diffs), ncols))
    for r, (a, b) in enumerate(diffs):
        D[r, a], D[r, b] = 1.0, -1.0
    rows.append(D * math.sqrt(lam_smooth * m))
    return np.vstack(rows)


def _lsq(X, y, lb, ub, penalty=None, gram=None):
    """Bounded least squares; ``penalty`` (N cells, ridge, smooth) adds the Preisach penalty rows,
    scaled like the data (the relay columns share one physical scale: the penalty acts on the
    unscaled weights, mean squared column norm m). ``gram`` = (X'X, X'y) when the caller has it (the
    same rows: a creep iteration reuses the core columns' blocks, see _fit_class)."""
    n = X.shape[0]
    G, b = gram if gram is not None else (X.T @ X, X.T @ y)
    scale = np.sqrt(np.diag(G) / n)
    scale[scale == 0] = 1.0
    Gs = G / np.outer(scale, scale)
    bs = b / scale
    if penalty is not None:
        N, lam_r, lam_s = penalty
        nr = N * (N + 1) // 2
        m = float(np.sum(np.diag(G)[:nr]) / nr)  # mean squared column norm of the cells
        P = _penalty_rows(N, X.shape[1], lam_r, lam_s, m) / scale  # on scaled coefficients
        Gs = Gs + P.T @ P
    # the same objective on the triangular factor (||X t - y||^2 = ||R t - q||^2 + const): NNLS then
    # works on a p x p system instead of the rows
    tri = _cholesky(Gs, bs)
    if tri is None:  # not numerically positive definite: a QR of the scaled rows
        Xs = X / scale
        yy = y
        if penalty is not None:
            Xs = np.vstack([Xs, P])
            yy = np.r_[y, np.zeros(P.shape[0])]
        R = np.linalg.qr(np.column_stack([Xs, yy]), mode="r")
        p = Xs.shape[1]
        tri = (R[:p, :p], R[:p, p])
    A, q = tri
    lo, hi = lb * scale, ub * scale
    x = _sign_nnls(A, q, lo, hi)
    if x is None:  # a finite box bound is active (creep gains): the general bounded solver
        x = scipy.optimize.lsq_linear(A, q, bounds=(lo, hi), method="bvls", tol=1e-12).x
    return x / scale


def _cholesky(G, b):
    """(R, q) with R' R = G, R' q = b (R upper triangular), or None when G is not numerically
    positive definite."""
    try:
        L = np.linalg.cholesky(G)
    except np.linalg.LinAlgError:
        return None
    d = np.abs(np.diag(L))
    if not np.min(d) > 1e-7 * np.max(d):
        return None
    return L.T, scipy.linalg.solve_triangular(L, b, lower=True)


def _sign_nnls(A, b, lo, hi):
    """min ||A x - b|| with each x_i >= 0, <= 0 or free (bounds 0 / +-inf), by NNLS (compiled
    Lawson-Hanson: the same optimum as BVLS, ~40x faster on the Preisach's 300 columns): columns with
    x_i <= 0 are negated, a free x_i is split into two non-negative parts. Finite non-zero bounds are
    treated as free and checked on the solution: None when one is violated (the caller then solves the
    box problem)."""
    pos = (lo == 0) & (hi > 0)
    neg = (lo < 0) & (hi == 0)
    free = ~(pos | neg)
    cols = [A[:, pos | free], -A[:, neg], -A[:, free]]
    x_all, _ = scipy.optimize.nnls(np.column_stack(cols), b, maxiter=50 * A.shape[1])
    n1, n2 = int(np.sum(pos | free)), int(np.sum(neg))
    x = np.zeros(A.shape[1])
    x[pos | free] = x_all[:n1]
    x[neg] = -x_all[n1:n1 + n2]
    x[free] -= x_all[n1 + n2:]
    if np.any(x < lo) or np.any(x > hi):
        return None
    return x


def _fit_class(cols: _Columns, y_rows, kind, size, creep, sign, fit_rows, offset_col, sample_time):
    """(params, offset, prediction at every row) for one candidate fitted on the rows ``fit_rows``."""
    if kind in ("pi", "api"):
        r, P = cols.pi(size)
        X = P if kind == "pi" else np.column_stack([P, cols.poly()])
        nb = size  # sign-bounded columns
    else:
        edges, X = cols.everett(size) if kind == "everett" else cols.preisach(size)
        nb = X.shape[1] - 1
    ncore = X.shape[1]
    lb = np.full(ncore, -np.inf)
    ub = np.full(ncore, np.inf)
    if sign > 0:
        lb[:nb] = 0.0
    else:
        ub[:nb] = 0.0
    penalty = (size, PREISACH_RIDGE, PREISACH_SMOOTH) if kind in ("preisach", "everett") else None

    def make(theta, gains):
        cr = CreepParams(list(CREEP_TAUS), gains) if gains is not None else None
        if kind == "pi":
            return PIParams(r, _clean(theta[:size], sign), cr)
        if kind == "api":
            return APIParams(r, _clean(theta[:size], sign), theta[size:ncore], cr)
        cls = EverettParams if kind == "everett" else PreisachParams
        return cls(edges, _clean(theta[:nb], sign), cr, linear=float(theta[nb]))

    # the Gram blocks of the core columns on the fitted rows, shared by every solve below and by the
    # other candidate of this kind and size (with / without creep)
    Xf, yf = X[fit_rows], y_rows[fit_rows]
    gkey = (kind, size, "gram", hash(fit_rows.tobytes()))
    if gkey not in cols._cache:
        cols._cache[gkey] = (Xf.T @ Xf, Xf.T @ yf)
    G0, b0 = cols._cache[gkey]

    def solve(Xc, extra_free):
        Xa = Xc if offset_col is None else np.column_stack([Xc, offset_col])
        # creep gains in [0, CREEP_MAX_GAIN] each (a creep of a few % is physical and goes the way of the
        # step; the bound stops the modes from fitting what is not creep), the offset free
        lba = np.r_[lb, np.full(extra_free, CREEP_MIN_GAIN), np.full(int(offset_col is not None), -np.inf)]
        uba = np.r_[ub, np.full(extra_free, CREEP_MAX_GAIN), np.full(int(offset_col is not None), np.inf)]
        E = Xa[fit_rows][:, ncore:]  # the extra columns (creep, offset) on the fitted rows
        XtE = Xf.T @ E
        G = np.block([[G0, XtE], [XtE.T, E.T @ E]])
        th = _lsq(Xa[fit_rows], yf, lba, uba, penalty, gram=(G, np.r_[b0, E.T @ yf]))
        return th, Xa @ th

    theta, pred = solve(X, 0)
    gains = None
    if creep:
        for _ in range(_CREEP_ITERATIONS):
            # the creep columns D[Z_m[h]] = Z_m[D[h]] (LTI operators commute), with D[h] the current
            # prediction on the fitted rows and Z_m run at the rows' spacing (its time constants,
            # >= 10 ms, are long against it)
            dh = X @ theta[:ncore]
            Z = []
            for tau in CREEP_TAUS:
                am = math.exp(-sample_time * cols.step / tau)
                Z.append(scipy.signal.lfilter([1 - am], [1, -am], dh))
            th, pred = solve(np.column_stack([X, np.column_stack(Z)]), len(CREEP_TAUS))
            theta, gains = th[:ncore], th[ncore:ncore + len(CREEP_TAUS)]
            if offset_col is not None:
                theta = np.r_[theta, th[-1]]
        gains = [float(g) for g in gains]
    offset = float(theta[-1]) if offset_col is not None else 0.0
    return make(theta, gains), offset, pred


def _clean(w, sign):
    w = np.asarray(w, float).copy()
    w[np.abs(w) < 1e-15 * max(float(np.max(np.abs(w))), 1e-300)] = 0.0
    # the bounds hold to rounding: clip tiny opposite-sign values
    if sign > 0:
        w[w < 0] = 0.0
    else:
        w[w > 0] = 0.0
    return w


def _sizes(kind):
    return {"pi": PI_SIZES, "api": API_SIZES, "preisach": PREISACH_SIZES, "everett": EVERETT_SIZES}[kind]


def fit_hysteresis(u, y, num, den, sample_time: float, compliance: float, classes: Sequence[str] = DEFAULT_CLASSES,
                   sizes: dict | None = None, where: str = "") -> HysteresisFit:
    """Fit every class of ``classes`` (and size) to y ~ D[Gamma(u)], pick by held-out error in mN.

    u, y (N,): the quasi-static log's input [V] and output [um] (full rate); num/den: D_ij (unit DC gain);
    compliance: s_ii [um/mN] (the error scale); sizes: {kind: (sizes...)} to override the defaults.
    """
    u = np.asarray(u, float).reshape(-1)
    y = np.asarray(y, float).reshape(-1)
    if u.shape != y.shape or u.size < 100:
        raise PiezoUIOError(f"{where}: hysteresis fit needs u and y of one length >= 100")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise PiezoUIOError(f"{where}: non-finite samples in the quasi-static log")
    sizes_given = sizes
    if not compliance > 0:
        raise PiezoUIOError(f"{where}: the direct compliance {compliance!r} must be > 0 (the error scale)")
    classes = parse_classes(classes)
    cols = _Columns(u, *dynamics_filter(num, den, sample_time), sample_time)
    nrest = rest_samples(u)
    at_rest = nrest >= MIN_REST_SAMPLES
    baseline = float(np.mean(y[:nrest])) if at_rest else 0.0
    yr = (y - baseline)[cols.rows]
    offset_col = None if at_rest else np.ones(cols.rows.size)
    quiet = ~_after_steps(u, sample_time)[cols.rows]
    nruns = int(_runs(u)[-1]) + 1
    sizes = {**{k: _sizes(k) for k in ("pi", "api", "preisach", "everett")}, **(sizes or {})}
    selection = f"held-out: every 4th of {nruns} monotone runs of the voltage"
    if nruns < MIN_RUNS_SELECT:
        # a single period of a sine: nothing can be held out without losing a branch of the loop; a
        # classical PI of DEFAULT_PI_SIZE hysterons, or the first class / size asked for
        nz = np.sign(np.diff(u))
        nz = nz[nz != 0]
        if nz.size == 0 or np.all(nz == nz[0]):
            raise PiezoUIOError(f"{where}: the voltage has no turning point (at least one up and one down "
                                "run are needed)")
        first = classes[0] if tuple(classes) not in (CLASSES, DEFAULT_CLASSES) else "pi"
        kind = first.split("+")[0]
        size = (sizes[kind][0] if kind != "pi" or "pi" in (sizes_given or {}) else DEFAULT_PI_SIZE)
        classes, sizes = (first,), {**sizes, kind: (size,)}
        selection = (f"none: {nruns} monotone runs of the voltage (< {MIN_RUNS_SELECT}: nothing can be held out); "
                     f"{first} {size}, fitted on every sample (use a decaying sine to choose the class)")
        held = quiet.copy()
        fit_rows = quiet.copy()
    else:
        held = heldout_mask(u)[cols.rows] & quiet
        fit_rows = ~heldout_mask(u)[cols.rows] & quiet
    if held.sum() < 10 or fit_rows.sum() < 50:
        raise PiezoUIOError(f"{where}: too few samples away from the voltage steps to fit Gamma")
    # the transfer's sign: least-squares gain of y on D[u]
    du = cols.filt(u)
    sign = 1 if float(du @ yr) >= 0 else -1
    table = []
    best = None
    for name in classes:
        kind, creep = name.split("+")[0], name.endswith("+creep")
        for n in sizes[kind]:
            params, off, pred = _fit_class(cols, yr, kind, int(n), creep, sign, fit_rows, offset_col, sample_time)
            e = pred - yr
            row = {"class": name, "size": int(n), "parameters": int(params.size + (3 if creep else 0)),
                   "fit_rms_um": float(np.sqrt(np.mean(e[fit_rows] ** 2))),
                   "heldout_rms_um": float(np.sqrt(np.mean(e[held] ** 2))),
                   "heldout_max_um": float(np.max(np.abs(e[held])))}
            row["heldout_rms_mN"] = row["heldout_rms_um"] / compliance
            row["heldout_max_mN"] = row["heldout_max_um"] / compliance
            table.append(row)
            score = row["heldout_rms_mN"]
            if best is None or score < best[0] * (1 - _PREFER_SMALLER) or (
                    score < best[0] and row["parameters"] <= best[1]["parameters"]):
                best = (score, row)
    chosen = best[1]
    for row in table:
        row["chosen"] = row is chosen
    kind, creep = chosen["class"].split("+")[0], chosen["class"].endswith("+creep")
    params, off, pred = _fit_class(cols, yr, kind, chosen["size"], creep, sign, quiet, offset_col, sample_time)
    e = (pred - yr)[quiet]
    return HysteresisFit(params=params, name=chosen["class"], size=chosen["size"], offset=off, baseline=baseline,
                         sign=sign, rms=float(np.sqrt(np.mean(e ** 2))), range=float(np.ptp(yr)), table=table,
                         at_rest=at_rest,
                         info={"sample_time": sample_time, "rest_samples": nrest, "decimation": cols.step,
                               "selection": selection,
                               "heldout_fraction": float(held.mean()), "compliance": compliance})


def format_class_table(tables: dict) -> list[str]:
    """Lines of the class table of the identify report: {key: table} -> text."""
    lines = ["Gamma: every class on the held-out part of the quasi-static logs (error in um, and in mN = um / "
             "direct compliance; * = chosen):"]
    lines.append("  key  class            size  params   fit RMS um  held-out RMS um  RMS mN   max mN")
    for key, table in tables.items():
        for r in table:
            lines.append(f"  {key}   {r['class']:15s} {r['size']:5d} {r['parameters']:7d}   {r['fit_rms_um']:10.4f}"
                         f"  {r['heldout_rms_um']:15.4f}  {r['heldout_rms_mN']:7.4f}  {r['heldout_max_mN']:7.4f}"
                         f" {'*' if r.get('chosen') else ''}")
    return lines
