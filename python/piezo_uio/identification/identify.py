"""Identification of the 2-DoF piezo model from calibration logs (paper Sections 3.1-3.3).

Three experiments, six logs (CSV / .mat / .npy, read with :func:`piezo_uio.logs.read_log`):

* **step-y, step-z** -- a voltage step (the paper uses 5 V) on one input, the other at 0 V, from rest.
  Gives D(s): the direct and the cross transfer of the excited input (step-y: D_yy from y, D_zy from z).
  The pre-step baseline (sensor offset) is removed. Two estimators are run on every transfer and
  compared on the data (simulation fit %, ``100 (1 - ||y - y_model|| / ||y - mean y||)`` over the
  post-step samples):

  - ``armax``: the paper's choice. A(q) y = B(q) u + C(q) e with na = nb = nc = ``order`` (B with lags
    1..order: the ZOH plant has no feed-through), estimated by extended least squares and refined by
    the prediction-error method (scipy.optimize.least_squares on (A y - B u) / C); converted to
    continuous time exactly (ZOH inverse, pole by pole: s_i = ln(z_i) / Ts and the residues mapped
    back, see :func:`discrete_to_continuous`).
  - ``oe``: output error in continuous time: D(s) parametrised by its poles (one (wn, zeta) per complex
    pair, one real pole per remaining order) and a numerator normalised to N(0) = 1, its exact
    step response at the sample instants (residues) fitted to the measured one by
    scipy.optimize.least_squares, started from the ARMAX estimate.

  The one with the better fit is kept per transfer (``method="auto"``, the default; ``"armax"`` or
  ``"oe"`` force one). D is written DC-normalised (D_ij(0) = 1): the static gain lives in Gamma, which
  is identified from the sines (the step's own static gain is reported as a consistency check).

* **sine-y, sine-z** -- a quasi-static sine (0.1 Hz in the paper) on one input. Gives the four PI
  operators Gamma_ij (:func:`fit_prandtl_ishlinskii`): n hysterons, thresholds r_k = A k / n (k = 0..n-1,
  A the largest |U| of the log), weights of one sign by bounded linear least squares
  (scipy.optimize.lsq_linear; both signs tried, the better kept: the cross transfers have a negative
  static gain, written as a PI negative as a whole, see :mod:`piezo_uio.model.model`), and a displacement
  offset fitted and reported, not folded into the operator. In :func:`identify_model` the play
  outputs are passed through the identified D_ij before the least squares (y = D[Gamma(u)] + offset,
  still linear in the weights), so that the small phase lag of D at 0.1 Hz does not bias the weights.

* **push-y, push-z** -- U = 0 and slow pushes on one axis, with the reference force sensor (Fy, Fz).
  Gives all four compliances s_ij by least squares on the quasi-static samples
  (``y = off - s_yy Fy - s_yz Fz``, ``z = off - s_zy Fy - s_zz Fz``, one offset per log and output),
  with standard errors from the residuals (computed on samples decimated to be about independent).

Every log is checked for what it claims (excited axis, amplitude, duration, sample time, the other axis
at rest, force columns for the pushes); a wrong or unusable log raises :class:`LogError` naming the file.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import scipy.optimize
import scipy.signal

from piezo_uio.errors import LogError, PiezoUIOError
from piezo_uio.hysteresis.operators import hysteresis_to_dict
from piezo_uio.model.model import TRANSFERS, Model

__all__ = [
    "PIFit",
    "TransferFit",
    "play_matrix",
    "default_thresholds",
    "fit_prandtl_ishlinskii",
    "fit_step_armax",
    "fit_step_oe",
    "fit_step",
    "discrete_to_continuous",
    "step_response",
    "fit_compliance",
    "identify_model",
    "identify_from_chunks",
    "format_identification_report",
    "DEFAULT_ORDER",
    "DEFAULT_HYSTERONS",
]

DEFAULT_ORDER = 3
DEFAULT_HYSTERONS = 15

#: log checks
_MIN_AMPLITUDE_V = 0.5  #: smallest usable excitation [V]
_REST_V = 0.05  #: an axis "at rest" stays within this [V] (or 2 % of the excitation)
_MIN_PRE_SAMPLES = 20  #: samples before a step (baseline)
_MIN_POST_S = 0.03  #: [s] after a step (the slowest real pole of the paper is 52 Hz: tau ~3 ms)
_MAX_SINE_HZ = 2.0  #: a "quasi-static" sine
_TS_TOL = 1e-3  #: relative sample-time agreement between the logs
_MIN_FORCE_MN = 0.5  #: smallest usable push [mN]


# ==================================================================================================
# Prandtl-Ishlinskii
# ==================================================================================================


def play_matrix(u, thresholds) -> np.ndarray:
    """Play outputs (N, n) of the thresholds on u (N,), zero initial states (compiled core)."""
    from piezo_uio import _core

    u = np.ascontiguousarray(u, dtype=float)
    r = np.asarray(thresholds, dtype=float)
    P = np.empty((u.size, r.size))
    for i, ri in enumerate(r):
        P[:, i] = _core.PrandtlIshlinskii(np.array([ri]), np.array([1.0])).run(u)
    return P


def default_thresholds(u, n_hysterons: int = DEFAULT_HYSTERONS) -> np.ndarray:
    """r_k = A k / n, k = 0..n-1, A = max |u| (r_0 = 0 is the linear term; every play is exercised)."""
    a = float(np.max(np.abs(u)))
    if not (a > 0 and math.isfinite(a)):
        raise PiezoUIOError("fit_prandtl_ishlinskii: the input is zero (nothing to fit)")
    n = int(n_hysterons)
    if n < 1:
        raise PiezoUIOError(f"n_hysterons must be >= 1, got {n_hysterons!r}")
    return a * np.arange(n) / n


@dataclass
class PIFit:
    """Result of :func:`fit_prandtl_ishlinskii`.

    thresholds, weights (n,): the operator (weights all >= 0 or all <= 0); offset [um]: the fitted
    displacement offset (y ~ offset + Gamma(u)); sign +1 / -1; rms [um], range [um] and rms_pct (RMS as
    % of the range of y) over the fitted samples; n_samples fitted.
    """

    thresholds: np.ndarray
    weights: np.ndarray
    offset: float
    sign: int
    rms: float
    range: float
    rms_pct: float
    n_samples: int
    info: dict = field(default_factory=dict)

    @property
    def operator(self):
        """A fresh ``piezo_uio.PrandtlIshlinskii`` (compiled core) with these thresholds and weights."""
        from piezo_uio import _core

        return _core.PrandtlIshlinskii(np.asarray(self.thresholds, float), np.asarray(self.weights, float))

    @property
    def params(self):
        from piezo_uio.model.model import PIParams

        return PIParams(self.thresholds, self.weights)

    def predict(self, u, include_offset: bool = True) -> np.ndarray:
        """offset + Gamma(u) from rest (zero play states)."""
        g = self.operator.run(np.ascontiguousarray(u, dtype=float))
        return g + self.offset if include_offset else g

    def error(self, u, y, mask=None) -> dict:
        """RMS / max error [um] and RMS in % of the range of y[mask] of predict(u) against y."""
        e = self.predict(u) - np.asarray(y, float)
        m = slice(None) if mask is None else np.asarray(mask, bool)
        yr = np.asarray(y, float)[m]
        rng = float(np.max(yr) - np.min(yr))
        rms = float(np.sqrt(np.mean(e[m] ** 2)))
        return {"rms": rms, "max": float(np.max(np.abs(e[m]))), "range": rng,
                "rms_pct": 100.0 * rms / rng if rng > 0 else float("nan")}

    def figure(self, path, u, y, title: str = "") -> str:
        """PNG: measured and fitted loop, and the error against time (sample index)."""
        from piezo_uio import plots

        plt = plots.plt
        fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
        yh = self.predict(u)
        ax[0].plot(u, y, color="0.6", lw=0.8, label="measured")
        ax[0].plot(u, yh, color="C1", lw=0.8, label=f"PI, {len(self.weights)} hysterons")
        ax[0].set_xlabel("u [V]")
        ax[0].set_ylabel("y [um]")
        ax[0].legend(fontsize=8)
        ax[0].grid(True, alpha=0.3)
        e = yh - np.asarray(y, float)
        plots._line(ax[1], np.arange(e.size), e, lw=0.5)
        ax[1].set_xlabel("sample")
        ax[1].set_ylabel("model - measured [um]")
        ax[1].grid(True, alpha=0.3)
        if title:
            fig.suptitle(title)
        return plots._save(fig, str(path))


def fit_prandtl_ishlinskii(u, y, n_hysterons: int = DEFAULT_HYSTERONS, thresholds=None, sign="auto",
                           fit_offset: bool = True, mask=None,
                           filter: Callable[[np.ndarray], np.ndarray] | None = None) -> PIFit:
    """Fit a classical PI y ~ offset + sum_k w_k play(u; r_k) (constrained linear least squares).

    u, y (N,): input [V] and output [um], the operator runs from rest over all of u; ``mask`` (N,) bool
    selects the samples that enter the least squares (e.g. skip a transient), default all.
    thresholds: default :func:`default_thresholds` (r_k = A k / n). sign: "auto" (both signs tried, the
    smaller residual kept), +1 (weights >= 0) or -1 (weights <= 0). fit_offset: fit the constant.
    filter: optional linear map applied to every play column before the fit (e.g. the dynamics D with
    unit DC gain: y = D[Gamma(u)] + offset); the constant column is not filtered.
    """
    u = np.asarray(u, dtype=float).reshape(-1)
    y = np.asarray(y, dtype=float).reshape(-1)
    if u.shape != y.shape:
        raise PiezoUIOError(f"fit_prandtl_ishlinskii: u {u.shape} and y {y.shape} differ in length")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise PiezoUIOError("fit_prandtl_ishlinskii: non-finite samples in u or y")
    r = default_thresholds(u, n_hysterons) if thresholds is None else np.asarray(thresholds, float)
    if r.ndim != 1 or r.size == 0 or np.any(r < 0) or np.any(np.diff(r) <= 0):
        raise PiezoUIOError("fit_prandtl_ishlinskii: thresholds must be >= 0 and strictly increasing")
    n = r.size
    P = play_matrix(u, r)
    if filter is not None:
        P = np.column_stack([filter(P[:, i]) for i in range(n)])
    m = np.ones(u.size, bool) if mask is None else np.asarray(mask, bool).reshape(-1)
    if m.shape != u.shape or m.sum() < n + 1:
        raise PiezoUIOError(f"fit_prandtl_ishlinskii: need at least {n + 1} fitted samples")
    X = np.column_stack([P, np.ones(u.size)]) if fit_offset else P
    Xm, ym = X[m], y[m]
    # column scaling for conditioning (the play columns have the size of u)
    scale = np.maximum(np.sqrt(np.mean(Xm ** 2, axis=0)), 1e-300)
    signs = (1, -1) if sign == "auto" else (int(sign),)
    if any(s not in (1, -1) for s in signs):
        raise PiezoUIOError(f"fit_prandtl_ishlinskii: sign must be 'auto', 1 or -1, got {sign!r}")
    best = None
    for s in signs:
        lb = np.zeros(X.shape[1]) if s > 0 else np.full(X.shape[1], -np.inf)
        ub = np.full(X.shape[1], np.inf) if s > 0 else np.zeros(X.shape[1])
        if fit_offset:
            lb[-1], ub[-1] = -np.inf, np.inf
        res = scipy.optimize.lsq_linear(Xm / scale, ym, bounds=(lb, ub), method="bvls", tol=1e-12)
        theta = res.x / scale
        cost = float(np.sum((Xm @ theta - ym) ** 2))
        if best is None or cost < best[0]:
            best = (cost, s, theta)
    cost, s, theta = best
    w = theta[:n].copy()
    w[np.abs(w) < 1e-15 * max(np.max(np.abs(w)), 1e-300)] = 0.0
    if np.all(w == 0):
        raise PiezoUIOError("fit_prandtl_ishlinskii: all weights are zero (no response to u)")
    offset = float(theta[n]) if fit_offset else 0.0
    rms = math.sqrt(cost / m.sum())
    rng = float(np.max(ym) - np.min(ym))
    return PIFit(thresholds=r, weights=w, offset=offset, sign=s, rms=rms, range=rng,
                 rms_pct=100.0 * rms / rng if rng > 0 else float("nan"), n_samples=int(m.sum()),
                 info={"filtered": filter is not None})


# ==================================================================================================
# D(s) from steps
# ==================================================================================================


@dataclass
class TransferFit:
    """One D_ij from a step. num/den: continuous, descending powers of s, DC-normalised (D(0) = 1);
    gain: static gain of the measured step [um per unit of the step indicator]; fit_pct: simulation
    fit (%), rms [um]; poles, zeros [rad/s]; resonances [(wn Hz, zeta)], real poles [Hz]."""

    method: str
    num: np.ndarray
    den: np.ndarray
    gain: float
    fit_pct: float
    rms: float
    model_response: np.ndarray
    info: dict = field(default_factory=dict)

    @property
    def poles(self) -> np.ndarray:
        return np.roots(self.den) if self.den is not None else np.array([])

    @property
    def zeros(self) -> np.ndarray:
        return np.roots(self.num) if self.num is not None and len(self.num) > 1 else np.array([])

    @property
    def resonances(self) -> list[tuple[float, float]]:
        out = []
        for p in self.poles:
            if p.imag > 0:
                wn = abs(p)
                out.append((wn / (2 * math.pi), -p.real / wn))
        return sorted(out)

    @property
    def real_poles_hz(self) -> list[float]:
        return sorted(-p.real / (2 * math.pi) for p in self.poles if abs(p.imag) <= 1e-9 * abs(p))

    def summary(self) -> dict:
        return {
            "method": self.method, "fit_pct": self.fit_pct, "rms_um": self.rms, "static_gain": self.gain,
            "num": None if self.num is None else np.asarray(self.num).tolist(),
            "den": None if self.den is None else np.asarray(self.den).tolist(),
            "resonances_hz_zeta": [list(r) for r in self.resonances],
            "real_poles_hz": self.real_poles_hz,
            "zeros_rad_s": [[float(z.real), float(z.imag)] for z in self.zeros],
            **{k: v for k, v in self.info.items() if isinstance(v, (int, float, str, bool))},
        }


def _fit_pct(y, yhat) -> float:
    y = np.asarray(y, float)
    den = np.linalg.norm(y - np.mean(y))
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den)) if den > 0 else float("nan")


def discrete_to_continuous(b, a, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact inverse of the ZOH discretisation of a strictly proper transfer with distinct poles.

    H(z) = (b_1 z^(n-1) + ... + b_n) / (z^n + a_1 z^(n-1) + ... + a_n) (b: n coefficients, a: n + 1).
    With the partial fractions H = sum rho_i / (z - z_i) and G = sum R_i / (s - s_i): s_i = ln(z_i) / Ts,
    R_i = rho_i s_i / (z_i - 1). Raises PiezoUIOError when a pole has no continuous counterpart (on the
    negative real axis, at z = 1 or repeated).
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    n = a.size - 1
    if b.size != n:
        raise PiezoUIOError("discrete_to_continuous: b must have len(a) - 1 coefficients")
    z = np.roots(a)
    for i, zi in enumerate(z):
        if abs(zi.imag) <= 1e-12 and zi.real <= 0:
            raise PiezoUIOError(f"discrete pole {zi.real:.4g} on the negative real axis: no continuous equivalent")
        if abs(zi - 1.0) < 1e-12:
            raise PiezoUIOError("discrete pole at z = 1: no finite DC gain")
        for zj in z[:i]:
            if abs(zi - zj) < 1e-9:
                raise PiezoUIOError("repeated discrete poles: not supported")
    da = np.polyder(a)
    rho = np.polyval(b, z) / np.polyval(da, z)
    s = np.log(z.astype(complex)) / Ts
    R = rho * s / (z - 1.0)
    num = np.zeros(n, dtype=complex)
    for i in range(n):
        num += R[i] * np.poly(np.delete(s, i)) if n > 1 else R[i]
    den = np.poly(s)
    return np.real(num), np.real(den)


def step_response(num, den, t) -> np.ndarray:
    """Continuous step response of num/den at times t >= 0 (residues; distinct poles)."""
    num = np.atleast_1d(np.asarray(num, float))
    den = np.asarray(den, float)
    p = np.roots(den)
    dd = np.polyder(den)
    res = np.polyval(num, p) / (p * np.polyval(dd, p))
    t = np.asarray(t, float)
    # elementwise (no BLAS call: a threaded matrix product is slow on a loaded machine)
    y = num[-1] / den[-1] + np.real((np.exp(np.outer(t, p)) * res).sum(axis=1))
    return y


def _step_data(u_step, y, k0: int, n_pre: int):
    """Indicator (0 / 1) and baseline-free response around the step at k0."""
    lo = max(0, k0 - n_pre)
    yy = np.asarray(y[lo:], float)
    base = float(np.mean(y[lo:k0])) if k0 > lo else 0.0
    ind = np.zeros(yy.size)
    ind[k0 - lo:] = 1.0
    return ind, yy - base, k0 - lo, base


@functools.cache  # (the check once per process, not once per fit)
def _iir_kernel():
    """``f(b, a, x)`` = scipy.signal.lfilter(b, a, x) for 1-D float64 ``x`` and ``a[0] = 1``: the compiled
    kernel that lfilter calls after its checks (the same values, without ~30 us of checks per call, which
    the ARMAX fit makes tens of thousands of times), or lfilter itself where scipy has no such kernel."""
    try:
        from scipy.signal import _sigtools

        kernel = _sigtools._linear_filter
        b, a, x = np.array([0.5, 0.25, -0.125]), np.array([1.0, -0.5, 0.0625]), np.linspace(-1.0, 2.0, 7)
        if np.array_equal(kernel(b, a, x, -1), scipy.signal.lfilter(b, a, x)):
            return lambda b, a, x: kernel(b, a, x, -1)
    except (ImportError, AttributeError, TypeError, ValueError):
        pass
    return scipy.signal.lfilter


def _armax_residual(yy, u, n: int):
    """The prediction error e = (A / C) y - (B / C) u of an ARMAX model with parameters
    p = [a_1..a_n, b_1..b_n, c_1..c_nc], and its Jacobian by forward differences.

    The Jacobian is scipy's "2-point" difference, element for element (the step
    sqrt(eps) max(1, |p_i|) with the sign of p_i, divided by the step as represented): the optimiser's
    path is the one of ``jac="2-point"``, on every scipy version. It costs less because a changed a_i
    leaves the filtered input term as it was, and a changed b_i the filtered output term: they are reused
    (the same arrays, so the same sums), 4 n filters per Jacobian instead of 6 n."""
    one, zero = np.ones(1), np.zeros(1)
    lfilter = _iir_kernel()

    # (called under np.errstate(all="ignore"): a trial point with an unstable C gives inf residuals,
    # replaced by 1e12 and refused later)
    def terms(p):  # (np.concatenate, not np.r_: the same arrays, a third of the cost of each call)
        A = np.concatenate((one, p[:n]))
        B = np.concatenate((zero, p[n:2 * n]))
        C = np.concatenate((one, p[2 * n:]))
        return lfilter(A, C, yy), lfilter(B, C, u)

    def finish(ty, tu):
        r = ty - tu
        if np.isfinite(r.sum()):  # every element finite (a sum that overflows takes the long way)
            return r
        return np.where(np.isfinite(r), r, 1e12)

    last = {}

    def resid(p):
        p = np.asarray(p, float)
        with np.errstate(all="ignore"):
            ty, tu = terms(p)
            last.clear()
            last.update(x=p.copy(), ty=ty, tu=tu)
            return finish(ty, tu)

    eps_sqrt = np.finfo(np.float64).eps ** 0.5

    def jac(p):
        p = np.asarray(p, float)
        with np.errstate(all="ignore"):
            if "x" in last and np.array_equal(last["x"], p):
                ty0, tu0 = last["ty"], last["tu"]
            else:
                ty0, tu0 = terms(p)
            f0 = finish(ty0, tu0)
            h = eps_sqrt * ((p >= 0).astype(float) * 2 - 1) * np.maximum(1.0, np.abs(p))
            J = np.empty((f0.size, p.size))
            C0 = np.concatenate((one, p[2 * n:]))
            for i in range(p.size):
                x1 = p.copy()
                x1[i] = p[i] + h[i]
                if i < n:  # A changed: (B / C) u as it was
                    fi = finish(lfilter(np.concatenate((one, x1[:n])), C0, yy), tu0)
                elif i < 2 * n:  # B changed: (A / C) y as it was
                    fi = finish(ty0, lfilter(np.concatenate((zero, x1[n:2 * n])), C0, u))
                else:
                    fi = finish(*terms(x1))
                J[:, i] = (fi - f0) / ((p[i] + h[i]) - p[i])
        return J

    return resid, jac


def fit_step_armax(y, k0: int, Ts: float, order: int = DEFAULT_ORDER, n_pre: int = 200,
                   nc: int | None = None, pem: bool = True) -> TransferFit:
    """ARMAX (na = nb = order, nc = order by default) on a step at sample k0 (see the module doc)."""
    u, yy, j0, base = _step_data(None, y, k0, n_pre)
    n = int(order)
    nc = n if nc is None else int(nc)
    N = yy.size
    if N - j0 < 10 * n:
        raise PiezoUIOError("fit_step_armax: too few samples after the step")

    def lagmat(x, lags):
        out = np.zeros((N, lags))
        for i in range(1, lags + 1):
            out[i:, i - 1] = x[:-i]
        return out

    Ly, Lu = lagmat(yy, n), lagmat(u, n)
    # ARX start, then extended least squares (pseudo-linear regression)
    X = np.column_stack([-Ly, Lu])
    theta = np.linalg.lstsq(X, yy, rcond=None)[0]
    e = yy - X @ theta
    c = np.zeros(nc)
    for _ in range(15 if nc else 0):
        Xe = np.column_stack([-Ly, Lu, lagmat(e, nc)])
        th = np.linalg.lstsq(Xe, yy, rcond=None)[0]
        theta, c = th[:2 * n], th[2 * n:]
        cr = np.roots(np.r_[1.0, c])
        if cr.size and np.max(np.abs(cr)) >= 0.999:  # keep C stable (minimum phase)
            cr = np.where(np.abs(cr) >= 0.999, 0.99 * cr / np.abs(cr), cr)
            c = np.real(np.poly(cr))[1:]
        e = yy - Xe @ th
    if pem and nc:
        resid, jac = _armax_residual(yy, u, n)
        p = np.r_[theta, c]
        try:
            for _ in range(4):
                sol = scipy.optimize.least_squares(resid, p, method="lm", jac=jac, xtol=1e-12, ftol=1e-12,
                                                   max_nfev=300)
                p = sol.x.copy()
                cr = np.roots(np.r_[1.0, p[2 * n:]])
                out = np.abs(cr) >= 1.0
                if not out.any():
                    break
                cr[out] = 1.0 / np.conj(cr[out]) * 0.9999  # reflect inside: same noise spectrum
                p[2 * n:] = np.real(np.poly(cr))[1:]
            ar = np.roots(np.r_[1.0, p[:n]])
            cr = np.roots(np.r_[1.0, p[2 * n:]])
            if np.max(np.abs(ar)) < 1.0 and (cr.size == 0 or np.max(np.abs(cr)) < 1.0):
                theta, c = p[:2 * n], p[2 * n:]
        except (ValueError, np.linalg.LinAlgError):  # keep the ELS estimate
            pass
    a = np.r_[1.0, theta[:n]]
    b = theta[n:2 * n]
    ysim = scipy.signal.lfilter(np.r_[0.0, b], a, u)
    gain = float(np.sum(b) / np.sum(a))
    info = {"baseline_um": base, "nc": nc, "discrete_a": a.tolist(), "discrete_b": b.tolist()}
    try:
        num, den = discrete_to_continuous(b, a, Ts)
        num = np.trim_zeros(num / (num[-1] / den[-1]), "f")
        if np.any(np.roots(den).real >= 0):
            raise PiezoUIOError("unstable continuous poles")
    except PiezoUIOError as exc:
        num = den = None
        info["continuous"] = f"none ({exc})"
    post = slice(j0, None)
    return TransferFit("armax", num, den, gain, _fit_pct(yy[post], ysim[post]),
                       float(np.sqrt(np.mean((yy[post] - ysim[post]) ** 2))), ysim + base, info=info)


def _pole_params(poles):
    pairs = sorted([p for p in poles if p.imag > 1e-9 * abs(p)], key=abs)
    reals = sorted([p.real for p in poles if abs(p.imag) <= 1e-9 * abs(p)])
    return pairs, reals


def _spectral_inits(yy, j0, Ts, order):
    """Starting points for the output-error fit from the measured step alone: the resonances at the
    peaks of the spectrum of the differenced response, damping 0.01, real poles on a grid, N = 1."""
    n = int(order)
    npair, nreal = n // 2, n % 2
    h = np.diff(yy[j0:])
    nfft = 1 << int(math.ceil(math.log2(4 * max(h.size, 64))))
    f = np.fft.rfftfreq(nfft, Ts)
    spec = np.abs(np.fft.rfft(h * np.hanning(h.size), nfft))
    band = (f > 20.0) & (f < 0.4 / Ts)
    fb, sb = f[band], spec[band]
    peaks = [i for i in range(1, sb.size - 1) if sb[i] >= sb[i - 1] and sb[i] >= sb[i + 1]]
    peaks = sorted(peaks, key=lambda i: -sb[i])
    wres = [2 * math.pi * fb[i] for i in peaks[:npair]]
    while len(wres) < npair:
        wres.append(2.0 * (wres[-1] if wres else 2 * math.pi * 500.0))
    gain = float(np.mean(yy[-max(5, (yy.size - j0) // 10):]))
    inits = []
    for fr in ((30.0, 100.0, 300.0, 1000.0) if nreal else (None,)):
        pairs = [complex(-0.01 * w, w * math.sqrt(1 - 1e-4)) for w in sorted(wres)]
        reals = [-2 * math.pi * fr] * nreal if fr else []
        inits.append((pairs, reals, np.zeros(n - 1), gain))
    return inits


def fit_step_oe(y, k0: int, Ts: float, order: int = DEFAULT_ORDER, n_pre: int = 200,
                init: TransferFit | None = None, minimum_phase: bool = False) -> TransferFit:
    """Continuous-time output-error fit of a step at sample k0 (see the module doc).

    minimum_phase: constrain the zeros to the left half-plane (numerator coefficients > 0, exact for a
    numerator of degree <= 2, i.e. order <= 3). A sensor lag that the model does not have is otherwise
    fitted by right-half-plane zeros, which make the force path non-minimum phase (no inverse-dynamics
    observer can then be designed).

    Started from the ARMAX estimate ``init`` (when it has a usable continuous form) and from spectral
    guesses (:func:`_spectral_inits`); the best converged fit is kept.
    """
    u, yy, j0, base = _step_data(None, y, k0, n_pre)
    n = int(order)
    tpost = np.arange(yy.size - j0) * Ts  # y[j0] = S(0) = 0 (no feed-through)
    starts = _spectral_inits(yy, j0, Ts, n)
    if init is not None and init.den is not None:
        pairs, reals = _pole_params(np.roots(init.den))
        if len(pairs) * 2 + len(reals) == n and all(r < 0 for r in reals) and all(p.real < 0 for p in pairs):
            numn = np.asarray(init.num, float) / float(init.num[-1])
            w0 = float(np.exp(np.mean(np.log(np.abs(np.roots(init.den))))))
            q0 = (numn[::-1] * w0 ** np.arange(numn.size))[1:]
            starts.insert(0, (pairs, reals, np.r_[q0, np.zeros(n - 1 - q0.size)], init.gain, w0))
    best = None
    for st in starts:
        pairs, reals, q0, g0 = st[:4]
        poles0 = list(pairs) + [complex(r) for r in reals]
        w0 = st[4] if len(st) > 4 else float(np.exp(np.mean(np.log(np.abs(poles0)))))
        if len(st) <= 4:
            q0 = np.zeros(n - 1)
        mp = bool(minimum_phase)
        if mp:  # numerator prod (1 + s / a_i), a_i real in [ZMIN, ZMAX_TS / Ts]
            q0 = np.geomspace(3000.0, 30000.0, n - 1) if n > 2 else np.array([5000.0])
            q0 = np.clip(q0, _ZMIN * 1.01, _ZMAX_TS / Ts * 0.99)
        try:  # a short run from every start, then the best one is refined
            fit = _oe_from(yy, j0, tpost, n, pairs, reals, q0, g0, w0, mp, Ts, max_nfev=80)
        except (ValueError, np.linalg.LinAlgError, FloatingPointError):
            continue
        if best is None or fit[0] < best[0]:
            best = fit
    if best is None:
        raise PiezoUIOError("fit_step_oe: no starting point converged")
    try:
        best = _oe_from(yy, j0, tpost, n, None, None, None, None, w0, mp, Ts, max_nfev=600, p0=best[6],
                        structure=best[7])
    except (ValueError, np.linalg.LinAlgError, FloatingPointError):
        pass
    _, num, den, g, ysim, nfev = best[:6]
    post = slice(j0, None)
    num = num / (num[-1] / den[-1])
    return TransferFit("oe", np.trim_zeros(num, "f"), den, float(g), _fit_pct(yy[post], ysim[post]),
                       float(np.sqrt(np.mean((yy[post] - ysim[post]) ** 2))), ysim + base,
                       info={"baseline_um": base, "nfev": int(nfev),
                             "minimum_phase": bool(minimum_phase)})


_ZMIN = 10.0  #: [rad/s] smallest constrained zero
_ZMAX_TS = 4.0  #: constrained zeros |s| <= 4 / Ts (farther ones act as sampling zeros near z = -1)


def _oe_from(yy, j0, tpost, n, pairs, reals, q0, g0, w0, minimum_phase=False, Ts=None, max_nfev=600,
             p0=None, structure=None):
    npair, nreal = structure if structure is not None else (n // 2, n % 2)
    if p0 is None:
        npair, nreal = len(pairs), len(reals)
        if minimum_phase:  # log a = lo + (hi - lo) sigmoid(theta): bounded, unconstrained for "lm"
            lo_, hi_ = math.log(_ZMIN), math.log(_ZMAX_TS / Ts)
            x = np.clip((np.log(q0) - lo_) / (hi_ - lo_), 1e-6, 1 - 1e-6)
            q0 = np.log(x / (1 - x))
        p0 = []
        for p in pairs:
            wn = abs(p)
            p0 += [math.log(wn), math.log(max(-p.real / wn, 1e-6))]
        p0 += [math.log(-r) for r in reals]
        p0 = np.r_[p0, q0, g0]

    def build(p):
        poles = []
        for i in range(npair):
            wn, z = math.exp(min(p[2 * i], 50.0)), math.exp(min(p[2 * i + 1], 0.0))
            z = min(z, 0.999)
            poles += [complex(-z * wn, wn * math.sqrt(1 - z * z)), complex(-z * wn, -wn * math.sqrt(1 - z * z))]
        poles += [-math.exp(min(v, 50.0)) for v in p[2 * npair:2 * npair + nreal]]
        q = p[2 * npair + nreal:2 * npair + nreal + n - 1]
        den = np.real(np.poly(poles))
        if minimum_phase:
            lo_, hi_ = math.log(_ZMIN), math.log(_ZMAX_TS / Ts)
            a = np.exp(lo_ + (hi_ - lo_) / (1 + np.exp(-np.clip(q, -50, 50))))
            num = np.real(np.poly(-a)) / np.prod(a) * den[-1]
            return num, den, p[-1]
        num_asc = np.r_[1.0, q] / w0 ** np.arange(n)
        num = num_asc[::-1] * den[-1]
        return num, den, p[-1]

    def model(p):
        num, den, g = build(p)
        out = np.zeros(yy.size)
        with np.errstate(all="ignore"):
            out[j0:] = g * step_response(num, den, tpost)
        if not np.all(np.isfinite(out)):
            out[:] = 1e6
        return out

    sol = scipy.optimize.least_squares(lambda p: model(p) - yy, p0, method="lm", xtol=1e-12, ftol=1e-12,
                                       max_nfev=max_nfev)
    num, den, g = build(sol.x)
    ysim = model(sol.x)
    return float(np.sum((ysim - yy) ** 2)), num, den, g, ysim, sol.nfev, sol.x, (npair, nreal)


def fit_step(y, k0: int, Ts: float, order: int = DEFAULT_ORDER, method: str = "auto",
             n_pre: int = 200, minimum_phase: bool = False) -> dict:
    """Both estimators on one transfer -> {"armax": TransferFit, "oe": TransferFit or None,
    "chosen": TransferFit, "reason": str}. method "auto" keeps the better simulation fit."""
    if method not in ("auto", "armax", "oe"):
        raise PiezoUIOError(f"method must be 'auto', 'armax' or 'oe', got {method!r}")
    ar = fit_step_armax(y, k0, Ts, order, n_pre)
    try:
        oe = fit_step_oe(y, k0, Ts, order, n_pre, init=ar, minimum_phase=minimum_phase)
        oe_err = ""
    except (PiezoUIOError, ValueError, np.linalg.LinAlgError) as exc:
        oe, oe_err = None, str(exc)
    if method == "armax" and ar.den is None:
        raise PiezoUIOError(f"ARMAX fit has no continuous-time equivalent: {ar.info.get('continuous')}")
    if oe is None and ar.den is None:
        raise PiezoUIOError(f"no usable fit: ARMAX {ar.info.get('continuous')}; output error: {oe_err}")
    if method == "armax" or oe is None:
        chosen = ar
    elif ar.den is None:
        chosen = oe
    elif method == "oe":
        chosen = oe
    else:
        chosen = oe if oe.fit_pct >= ar.fit_pct else ar
    if minimum_phase and chosen is ar and np.any(ar.zeros.real > 0):
        chosen = oe if oe is not None else ar
    reason = (f"{chosen.method}: fit {chosen.fit_pct:.3f} % (armax {ar.fit_pct:.3f} %, "
              f"oe {oe.fit_pct:.3f} %)" if oe is not None else f"armax (output error failed: {oe_err})")
    if method == "oe" and oe is None:
        raise PiezoUIOError(f"output-error fit failed: {oe_err}")
    return {"armax": ar, "oe": oe, "chosen": chosen, "reason": reason}


# ==================================================================================================
# Compliance
# ==================================================================================================


def _quasi_static(F, Ts, frac=0.02, window_s=0.005):
    """Samples where the force (smoothed over ``window_s``) changes by less than ``frac`` of its range
    per ``window_s``."""
    k = max(1, int(round(window_s / Ts)))
    ker = np.ones(k) / k
    out = np.ones(F.shape[0], bool)
    for j in range(F.shape[1]):
        f = np.convolve(F[:, j], ker, mode="same")
        rate = np.abs(np.gradient(f)) * k
        rng = max(np.ptp(F[:, j]), 1e-12)
        out &= rate < frac * rng
    out[:k] = out[-k:] = False
    return out


def fit_compliance(pushes: Sequence[tuple[np.ndarray, np.ndarray]], Ts: float) -> dict:
    """s_p (2, 2) from push logs [(F (N, 2) [mN], delta (N, 2) [um]), ...] at U = 0.

    Least squares on the quasi-static samples: delta_i = off_(log, i) - s_i0 Fy - s_i1 Fz. Returns
    {"compliance", "stderr" (2, 2), "rms_um" (2,), "n_samples", "offsets"}.
    """
    rows_X, rows_y = [], []
    nlog = len(pushes)
    for li, (F, d) in enumerate(pushes):
        m = _quasi_static(F, Ts)
        if m.sum() < 50:
            raise PiezoUIOError("fit_compliance: fewer than 50 quasi-static samples in a push log")
        step = max(1, int(round(1e-3 / Ts)))  # about independent samples (1 ms apart)
        idx = np.flatnonzero(m)[::step]
        oh = np.zeros((idx.size, nlog))
        oh[:, li] = 1.0
        rows_X.append(np.column_stack([-F[idx], oh]))
        rows_y.append(d[idx])
    X = np.vstack(rows_X)
    Y = np.vstack(rows_y)
    S = np.zeros((2, 2))
    SE = np.zeros((2, 2))
    rms = np.zeros(2)
    offsets = np.zeros((nlog, 2))
    for i in range(2):
        th, *_ = np.linalg.lstsq(X, Y[:, i], rcond=None)
        r = Y[:, i] - X @ th
        dof = max(1, X.shape[0] - X.shape[1])
        s2 = float(r @ r) / dof
        cov = s2 * np.linalg.inv(X.T @ X)
        S[i] = th[:2]
        SE[i] = np.sqrt(np.diag(cov)[:2])
        rms[i] = math.sqrt(float(np.mean(r ** 2)))
        offsets[:, i] = th[2:]
    return {"compliance": S, "stderr": SE, "rms_um": rms, "n_samples": int(X.shape[0]), "offsets": offsets}


# ==================================================================================================
# Log checks
# ==================================================================================================

_AXIS = {"y": 0, "z": 1}
_UNAME = ("Uy", "Uz")
_FNAME = ("Fy", "Fz")


def _sample_time(chunk, where) -> float:
    t = np.asarray(chunk.t, float)
    if t.size < 100:
        raise LogError(f"{where}: only {t.size} samples (at least 100 needed)")
    return float(np.median(np.diff(t)))


def _complete(chunk, where, need_force=False):
    bad = ~chunk.valid
    if need_force:
        if chunk.F is None:
            raise LogError(f"{where}: no force columns Fy, Fz: a push log needs the reference force sensor")
        bad |= ~np.isfinite(chunk.F).all(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise LogError(f"{where}: {int(bad.sum())} invalid (NaN / inf) samples, first at sample {k + 1} "
                       f"(t = {chunk.t[k]:.6g} s): calibration logs must be complete")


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
    from piezo_uio.identification.hysteresis_fit import MIN_REST_SAMPLES, rest_samples

    j = _AXIS[axis]
    Ts = _sample_time(chunk, where)
    _complete(chunk, where)
    u = chunk.U[:, j]
    amp = float(np.max(np.abs(u)))
    if amp < _MIN_AMPLITUDE_V:
        other = chunk.U[:, 1 - j]
        if float(np.max(np.abs(other))) >= _MIN_AMPLITUDE_V:
            raise LogError(f"{where}: {_UNAME[j]} is at rest but {_UNAME[1 - j]} moves: this looks like a "
                           f"sine-{'yz'[1 - j]} log")
        raise LogError(f"{where}: no excitation on {_UNAME[j]} (max |{_UNAME[j]}| = {amp:.4g} V)")
    _check_other_axis(chunk, j, amp, where, "sine")
    t = chunk.t - chunk.t[0]
    act = np.flatnonzero(np.abs(u) > 1e-3 * amp)
    ua, ta = u[act[0]:], t[act[0]:]
    # dominant frequency from the spectrum (zero-padded)
    nfft = 1 << int(math.ceil(math.log2(8 * ua.size)))
    spec = np.abs(np.fft.rfft(ua - ua.mean(), nfft))
    f0 = float(np.fft.rfftfreq(nfft, Ts)[int(np.argmax(spec[1:]) + 1)])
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
    try:
        def resid(p):
            return p[0] * np.sin(2 * math.pi * p[1] * ta + p[2]) + p[3] - ua

        sol = scipy.optimize.least_squares(resid, [amp, f0, 0.0, 0.0], x_scale=[amp, max(f0, 1e-3), 1.0, amp],
                                           max_nfev=50)
        if float(np.sqrt(np.mean(sol.fun ** 2))) <= 0.05 * abs(sol.x[0]):
            kind = "sine"
    except (ValueError, np.linalg.LinAlgError):
        pass
    nrest = rest_samples(u)
    return {"amplitude_V": amp, "frequency_hz": f0, "periods": rev / 2.0, "reversals": int(rev),
            "rest_samples": int(nrest), "starts_at_rest": bool(nrest >= MIN_REST_SAMPLES), "kind": kind,
            "Ts": Ts, "samples": int(u.size)}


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
    qs = _quasi_static(F, Ts)
    if qs.sum() < 0.05 * qs.size or qs.sum() < 100:
        raise LogError(f"{where}: too few quasi-static samples ({int(qs.sum())}): the pushes must be slow "
                       "or held")
    return {"max_force_mN": float(np.max(np.abs(F[:, j]))), "Ts": Ts, "quasi_static_samples": int(qs.sum()),
            "samples": int(F.shape[0])}


# ==================================================================================================
# The whole identification
# ==================================================================================================

_LOG_NAMES = ("step_y", "step_z", "sine_y", "sine_z", "push_y", "push_z")


def _dyn_filter(num, den, Ts):
    """Exact ZOH discretisation of num/den (well-scaled realisation) -> x -> D[x] (lfilter)."""
    from piezo_uio.reference.plant import discretise

    ad, bd, c = discretise(num, den, Ts)
    b, a = scipy.signal.ss2tf(ad, bd.reshape(-1, 1), c.reshape(1, -1), np.zeros((1, 1)))
    b = np.asarray(b).reshape(-1)
    return lambda x: scipy.signal.lfilter(b, a, x)


def identify_from_chunks(chunks: Mapping[str, Any], names: Mapping[str, str] | None = None,
                         n_hysterons: int | None = None, order: int | None = None,
                         method: str = "auto", report_dir=None, hysteresis="auto") -> tuple[Model, dict]:
    """:func:`identify_model` on LogChunks already read ({"step_y": chunk, ...}); ``names`` label them."""
    from piezo_uio.identification.hysteresis_fit import parse_classes

    classes = parse_classes(hysteresis)
    names = {k: (names or {}).get(k, k.replace("_", "-") + " log") for k in _LOG_NAMES}
    missing = [k for k in _LOG_NAMES if k not in chunks]
    if missing:
        raise PiezoUIOError(f"identify: missing log(s) {', '.join(missing)}")
    if n_hysterons is not None:
        n_hysterons = int(n_hysterons)
        if not 1 <= n_hysterons <= 200:
            raise PiezoUIOError(f"--hysterons must be in 1..200, got {n_hysterons}")
    order = None if order is None else int(order)
    if order is not None and not 1 <= order <= 8:
        raise PiezoUIOError(f"--order must be in 1..8, got {order}")
    if method not in ("auto", "armax", "oe"):
        raise PiezoUIOError(f"--method must be auto, armax or oe, got {method!r}")
    checks = {}
    for k in _LOG_NAMES:
        kind, ax = k.split("_")
        fn = {"step": check_step_log, "sine": check_sine_log, "push": check_push_log}[kind]
        checks[k] = fn(chunks[k], ax, f"{names[k]} (given as the {kind}-{ax} log)")
    Ts = checks["step_y"]["Ts"]
    for k in _LOG_NAMES:
        if abs(checks[k]["Ts"] - Ts) > _TS_TOL * Ts:
            raise LogError(f"{names[k]}: sample time {checks[k]['Ts']:.6g} s differs from "
                           f"{names['step_y']}'s {Ts:.6g} s (all calibration logs must share one)")

    report: dict[str, Any] = {"sample_time": Ts, "order": order, "n_hysterons": n_hysterons,
                              "hysteresis_classes": list(classes),
                              "method": method, "logs": {}, "dynamics": {}, "hysteresis": {},
                              "compliance": {}, "figures": []}
    for k in _LOG_NAMES:
        report["logs"][k] = {"file": os.path.basename(str(names[k])),
                             **{a: b for a, b in checks[k].items() if a != "k0"}}

    # ---- D(s) from the steps: order and estimator chosen among the candidates whose sampled force path
    # is invertible (invariant zeros of (Ad, BF, C) inside the unit circle with a margin), best fit first
    # (piezo_uio.identification.selection)
    from piezo_uio.identification.selection import select_dynamics

    comp = fit_compliance([(chunks["push_y"].F, chunks["push_y"].delta),
                           (chunks["push_z"].F, chunks["push_z"].delta)], Ts)
    try:
        dyn, fits, selection = select_dynamics(chunks, checks, Ts, comp["compliance"], order=order,
                                               method=method)
    except ValueError as exc:
        raise PiezoUIOError(f"identify: {exc}") from None
    chosen_c = selection["candidates"][selection["chosen"]]
    report["order"] = chosen_c["order"]
    report["order_requested"] = order
    report["selection"] = selection
    report["warnings"] = list(selection["warnings"])
    report["minimum_phase"] = {"constrained": chosen_c["constrained"],
                               "strongly_detectable": bool(chosen_c["invertible"]),
                               "max_invariant_zero_abs": chosen_c["max_zero_abs"]}
    for j, ax in enumerate("yz"):
        for i, out in enumerate("yz"):
            key = out + ax
            res = fits[key]
            tf = res["chosen"]
            amp = checks[f"step_{ax}"]["amplitude_V"]
            report["dynamics"][key] = {
                "chosen": tf.method, "reason": res["reason"],
                "armax": res["armax"].summary(),
                "oe": res["oe"].summary() if res["oe"] is not None else None,
                "step_static_gain_um_per_V": tf.gain / amp,
            }

    # ---- Gamma from the quasi-static logs: every class, chosen by held-out error in mN
    # (piezo_uio.identification.hysteresis_fit; the columns pass through the identified D)
    from piezo_uio.identification.hysteresis_fit import fit_hysteresis

    hyst, pifits = {}, {}
    S_direct = comp["compliance"]
    sizes = None if n_hysterons is None else {"pi": (n_hysterons,), "api": (n_hysterons,)}
    report["hysteresis_selection"] = {}
    for j, ax in enumerate("yz"):
        ch = chunks[f"sine_{ax}"]
        u = ch.U[:, j]
        for i, out in enumerate("yz"):
            key = out + ax
            y = ch.delta[:, i]
            s_ii = float(S_direct[i, i])
            if not s_ii > 0:
                raise PiezoUIOError(f"identify: the direct compliance s_{out}{out} = {s_ii:.4g} um/mN is not "
                                    "positive: check the sign convention of the force sensor in the push logs")
            pf = fit_hysteresis(u, y, *dyn[key], Ts, s_ii, classes=classes, sizes=sizes,
                                where=f"{names[f'sine_{ax}']}: {key}")
            filt = _dyn_filter(*dyn[key], Ts)
            pifits[key] = (pf, u, y, filt)
            hyst[key] = pf.params
            amp = checks[f"step_{ax}"]["amplitude_V"]
            g_pi = float(pf.predict(np.array([amp]), include_offset=False)[0]) / amp
            report["hysteresis_selection"][key] = pf.table
            report["hysteresis"][key] = {
                "class": pf.name, "size": pf.size, "selection": pf.info["selection"],
                "rms_um": pf.rms, "range_um": pf.range, "rms_pct_range": pf.rms_pct, "offset_um": pf.offset,
                "baseline_um": pf.baseline, "started_at_rest": pf.at_rest,
                "sign": pf.sign, "n_hysterons": pf.size, "amplitude_V": float(np.max(np.abs(u))),
                "parameters": hysteresis_to_dict(pf.params),
                "step_gain_from_pi_um_per_V": g_pi,
                "step_gain_measured_um_per_V": report["dynamics"][key]["step_static_gain_um_per_V"],
            }
    # the voltage range the model is calibrated on (every calibration log)
    vrange = {}
    for j, name in enumerate(("Uy", "Uz")):
        lo = min(float(np.min(chunks[k].U[:, j])) for k in _LOG_NAMES)
        hi = max(float(np.max(chunks[k].U[:, j])) for k in _LOG_NAMES)
        vrange[name] = (lo, hi)
    report["voltage_range"] = {k: list(v) for k, v in vrange.items()}

    # ---- s_p from the pushes (fitted above)
    S = comp["compliance"]
    report["compliance"] = {"value": S.tolist(), "stderr": comp["stderr"].tolist(),
                            "rms_um": comp["rms_um"].tolist(), "n_samples": comp["n_samples"],
                            "offsets_um": comp["offsets"].tolist()}
    for key in ("yy", "zz"):
        i = 0 if key == "yy" else 1
        if not S[i, i] > 0:
            raise PiezoUIOError(f"identify: the direct compliance s_{key} = {S[i, i]:.4g} um/mN is not "
                                "positive: check the sign convention of the force sensor in the push logs")

    meta = {"identification": _jsonable(report)}
    model = Model.build(Ts, dyn, S, hyst, metadata=meta, name="identified", voltage_range=vrange)
    # figures
    if report_dir is not None:
        report["figures"] = _figures(report_dir, chunks, checks, fits, pifits, comp, Ts)
        meta["identification"]["figures"] = [os.path.basename(f) for f in report["figures"]]
        model = Model.build(Ts, dyn, S, hyst, metadata=meta, name="identified", voltage_range=vrange)
    return model, report


def identify_model(step_y, step_z, sine_y, sine_z, push_y, push_z, n_hysterons: int | None = None,
                   order: int | None = None, report_dir=None, method: str = "auto",
                   columns=None, hysteresis="auto") -> tuple[Model, dict]:
    """The model from the six calibration logs (paths). Returns (Model, report).

    The report (also stored, JSON-ready, in ``model.metadata["identification"]``) holds per transfer the
    step fit of both estimators and the one chosen, the PI fit (RMS in % of range, offset, weights) and
    the compliance with its standard error; with ``report_dir`` it also lists the PNGs written there
    (Fig. 2-style step responses, Fig. 3-style loops, the push fit). Every log problem is a LogError
    naming the file. ``columns``: a column mapping for the log reader (e.g. "y=disp_y").

    ``order`` None (default) compares the orders 3 and 4; ``method`` "auto" (default) compares ARMAX,
    output error and the per-transfer better of both; the candidate kept is the best fit among those
    whose sampled force path is invertible (:mod:`piezo_uio.identification.selection`; the table of every
    candidate is ``report["selection"]``). ``report["warnings"]`` says when the model written is not
    invertible (and what works) or the chosen fit sits on a bound of its parametrisation.
    """
    from piezo_uio.logs import read_log

    paths = dict(zip(_LOG_NAMES, (step_y, step_z, sine_y, sine_z, push_y, push_z)))
    chunks = {}
    for k, p in paths.items():
        if p is None:
            raise PiezoUIOError(f"identify: no {k.replace('_', '-')} log given")
        chunks[k] = read_log(p, columns=columns) if columns is not None else read_log(p)
    return identify_from_chunks(chunks, names={k: str(p) for k, p in paths.items()},
                                n_hysterons=n_hysterons, order=order, method=method, report_dir=report_dir,
                                hysteresis=hysteresis)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    return x


def _figures(report_dir, chunks, checks, fits, pifits, comp, Ts) -> list[str]:
    from piezo_uio import plots

    os.makedirs(report_dir, exist_ok=True)
    files = []
    # Fig. 2 style: measured step responses and the chosen models
    n = min(len(chunks["step_y"].t) - checks["step_y"]["k0"], len(chunks["step_z"].t) - checks["step_z"]["k0"])
    t = np.arange(n) * Ts
    meas, mod = {}, {}
    for ax in "yz":
        k0 = checks[f"step_{ax}"]["k0"]
        ch = chunks[f"step_{ax}"]
        pre = min(k0, 400)
        m = np.zeros((n, 2))
        d = np.zeros((n, 2))
        for i, out in enumerate("yz"):
            resp = fits[out + ax]["chosen"].model_response
            d[:, i] = resp[pre:pre + n]
            m[:, i] = ch.delta[k0:k0 + n, i]
        meas["U" + ax], mod["U" + ax] = m, d
    amp = checks["step_y"]["amplitude_V"]
    files.append(plots.save_step_responses(os.path.join(report_dir, "identify_steps.png"), t, mod, amp,
                                           measured=meas, title="Step responses: measured and identified D(s)",
                                           zoom_s=0.02))
    # Fig. 3 style: loops
    U, meas, mod = {}, {}, {}
    for j, ax in enumerate("yz"):
        ch = chunks[f"sine_{ax}"]
        U["U" + ax] = ch.U[:, j]
        m = np.zeros((ch.U.shape[0], 2))
        d = np.zeros_like(m)
        for i, out in enumerate("yz"):
            pf, u, y, filt = pifits[out + ax]
            m[:, i] = y
            d[:, i] = filt(pf.predict(u, include_offset=False)) + pf.offset + getattr(pf, "baseline", 0.0)
        meas["U" + ax], mod["U" + ax] = m, d
    files.append(plots.save_hysteresis_loops(os.path.join(report_dir, "identify_hysteresis.png"), U, mod,
                                             measured=meas, title="Hysteresis: measured and identified PI"))
    # pushes
    plt = plots.plt
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5))
    S = comp["compliance"]
    for li, ax in enumerate("yz"):
        ch = chunks[f"push_{ax}"]
        for i, out in enumerate("yz"):
            a = axes[li, i]
            a.plot(ch.F[:, li], ch.delta[:, i] - comp["offsets"][li, i], color="0.6", lw=0.8, label="measured")
            # the fit as the straight line it is (delta = -s F over the pushed range), not a curve drawn
            # from the noisy measured forces
            f_line = np.array([np.min(ch.F[:, li]), np.max(ch.F[:, li])])
            a.plot(f_line, -S[i, li] * f_line, color="C2", lw=1.2, label=f"fit: s_{out}{'yz'[li]} = {S[i, li]:.4g} um/mN")
            a.set_xlabel(f"F{ax} [mN], force sensor (reference)")
            a.set_ylabel(f"{out} [um]")
            a.grid(True, alpha=0.3)
            a.legend(fontsize=8)
    fig.suptitle("Compliance from the push logs")
    files.append(plots._save(fig, os.path.join(report_dir, "identify_compliance.png")))
    return files


def format_identification_report(report: Mapping[str, Any]) -> str:
    """The printed summary of :func:`identify_model`'s report."""
    nh = report.get("n_hysterons")
    L = [f"identification: Ts = {report['sample_time'] * 1e6:.4g} us, D order {report['order']}"
         + (" (chosen)" if report.get("order_requested", report["order"]) is None else "") + ", "
         f"Gamma classes {', '.join(report.get('hysteresis_classes', ['pi']))}"
         + (f" ({nh} hysterons)" if nh else "") + f", D estimator {report.get('method', 'auto')}"]
    L.append("logs:")
    for k, info in report["logs"].items():
        extra = []
        if "amplitude_V" in info:
            extra.append(f"{info['amplitude_V']:.4g} V")
        if "frequency_hz" in info:
            extra.append(f"{info['frequency_hz']:.4g} Hz, {info['periods']:.3g} periods")
        if "max_force_mN" in info:
            extra.append(f"max force {info['max_force_mN']:.4g} mN")
        L.append(f"  {k:7s} {info['file']}: {info['samples']} samples, " + ", ".join(extra))
    L.append("D(s) from the steps (simulation fit %, chosen estimator; resonance wn [Hz] / zeta; real pole [Hz]):")
    L.append("  key   ARMAX fit %   OE fit %   chosen  resonance        real pole  step gain [um/V]")
    for key in TRANSFERS:
        d = report["dynamics"][key]
        ch = d[d["chosen"]]
        res = ch["resonances_hz_zeta"]
        rs = ", ".join(f"{w:.2f}/{z:.4f}" for w, z in res) or "-"
        rp = ", ".join(f"{p:.1f}" for p in ch["real_poles_hz"]) or "-"
        oe = f"{d['oe']['fit_pct']:10.4f}" if d["oe"] else "    failed"
        L.append(f"  {key}  {d['armax']['fit_pct']:12.4f} {oe}   {d['chosen']:6s}  {rs:15s}  {rp:9s}  "
                 f"{d['step_static_gain_um_per_V']:.4f}")
    if report.get("selection"):
        from piezo_uio.identification.selection import format_selection

        L += format_selection(report["selection"])
    if report.get("hysteresis_selection"):
        from piezo_uio.identification.hysteresis_fit import format_class_table

        L += format_class_table(report["hysteresis_selection"])
        for key, h in report["hysteresis"].items():
            if str(h.get("selection", "")).startswith("none"):
                L.append(f"  {key}: no selection ({h['selection'][6:]}; the 'held-out' columns are the fit)")
    L.append("Gamma from the quasi-static logs (chosen class, all samples):")
    L.append("  key   class            RMS [um]   range [um]   RMS % of range   offset [um]   sign   "
             "gain at step [um/V] Gamma / step")
    for key in TRANSFERS:
        h = report["hysteresis"][key]
        cls = f"{h.get('class', 'pi')} {h.get('size', h.get('n_hysterons', ''))}"
        L.append(f"  {key}  {cls:15s} {h['rms_um']:9.4f}   {h['range_um']:10.3f}   {h['rms_pct_range']:14.3f}   "
                 f"{h['offset_um']:11.4f}   {'+' if h['sign'] > 0 else '-':>4s}   "
                 f"{h['step_gain_from_pi_um_per_V']:.4f} / {h['step_gain_measured_um_per_V']:.4f}")
    if report.get("voltage_range"):
        vr = report["voltage_range"]
        L.append("calibrated voltage range: " + ", ".join(f"{k} [{v[0]:.4g}, {v[1]:.4g}] V" for k, v in vr.items())
                 + " (estimate warns when a log leaves it)")
    c = report["compliance"]
    L.append("compliance s_p [um/mN] (+- standard error) from the pushes:")
    for i, out in enumerate("yz"):
        L.append("  " + "   ".join(f"s_{out}{'yz'[j]} = {c['value'][i][j]:.5f} +- {c['stderr'][i][j]:.2g}"
                                   for j in range(2)) + f"   (residual RMS {c['rms_um'][i]:.4f} um)")
    if report.get("figures"):
        L.append("figures: " + ", ".join(os.path.basename(f) for f in report["figures"]))
    for w in report.get("warnings") or ():
        L.append(f"WARNING: {w}")
    return "\n".join(L)
