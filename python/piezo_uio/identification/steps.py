"""D(s) from a voltage step: ARMAX and continuous output-error fits of one transfer (paper Section 3.1).

A step log (the paper uses 5 V) on one input, the other at 0 V, from rest, gives the direct and the
cross transfer of the excited input (step-y: D_yy from y, D_zy from z). The pre-step baseline (sensor
offset) is removed. Two estimators are run on every transfer and compared on the data (simulation
fit %, ``100 (1 - ||y - y_model|| / ||y - mean y||)`` over the post-step samples):

- ``armax``: the paper's choice. A(q) y = B(q) u + C(q) e with na = nb = nc = ``order`` (B with lags
  1..order: the ZOH plant has no feed-through), estimated by extended least squares and refined by
  the prediction-error method (scipy.optimize.least_squares on (A y - B u) / C); converted to
  continuous time exactly (ZOH inverse, pole by pole: s_i = ln(z_i) / Ts and the residues mapped
  back, see :func:`discrete_to_continuous`).
- ``oe``: output error in continuous time: D(s) parametrised by its poles (one (wn, zeta) per complex
  pair, one real pole per remaining order) and a numerator normalised to N(0) = 1, its exact
  step response at the sample instants (residues) fitted to the measured one by
  scipy.optimize.least_squares, started from the ARMAX estimate. With ``minimum_phase`` its zeros are
  held real and in [:data:`ZERO_MIN`, :data:`ZERO_MAX_TS` / Ts].

:func:`fit_step` runs both and keeps the one with the better fit (``method="auto"``; ``"armax"`` or
``"oe"`` force one). D is returned DC-normalised (D_ij(0) = 1): the static gain lives in Gamma, which
is identified from the quasi-static logs (the step's own static gain is kept as a consistency check).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize
import scipy.signal

from piezo_uio.errors import PiezoUIOError

__all__ = ["DEFAULT_ORDER", "METHODS", "ZERO_MIN", "ZERO_MAX_TS", "TransferFit", "check_method", "fit_step_armax",
           "fit_step_oe", "fit_step", "discrete_to_continuous", "step_response"]

DEFAULT_ORDER = 3
METHODS = ("auto", "armax", "oe")  #: the step-fit estimators: both compared ("auto"), or one
ZERO_MIN = 10.0  #: [rad/s] smallest constrained zero
ZERO_MAX_TS = 4.0  #: constrained zeros |s| <= 4 / Ts (farther ones act as sampling zeros near z = -1)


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


def _step_data(y, k0: int, n_pre: int):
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
    monic, no_lag0 = np.ones(1), np.zeros(1)  # the leading 1 of A and C, B's zero lag-0 term
    lfilter = _iir_kernel()

    # (called under np.errstate(all="ignore"): a trial point with an unstable C gives inf residuals,
    # replaced by 1e12 and refused later)
    def terms(p):  # (np.concatenate, not np.r_: the same arrays, a third of the cost of each call)
        A = np.concatenate((monic, p[:n]))
        B = np.concatenate((no_lag0, p[n:2 * n]))
        C = np.concatenate((monic, p[2 * n:]))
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
            C0 = np.concatenate((monic, p[2 * n:]))
            for i in range(p.size):
                x1 = p.copy()
                x1[i] = p[i] + h[i]
                if i < n:  # A changed: (B / C) u as it was
                    fi = finish(lfilter(np.concatenate((monic, x1[:n])), C0, yy), tu0)
                elif i < 2 * n:  # B changed: (A / C) y as it was
                    fi = finish(ty0, lfilter(np.concatenate((no_lag0, x1[n:2 * n])), C0, u))
                else:
                    fi = finish(*terms(x1))
                J[:, i] = (fi - f0) / ((p[i] + h[i]) - p[i])
        return J

    return resid, jac


def fit_step_armax(y, k0: int, Ts: float, order: int = DEFAULT_ORDER, n_pre: int = 200,
                   nc: int | None = None, pem: bool = True) -> TransferFit:
    """ARMAX (na = nb = order, nc = order by default) on a step at sample k0 (see the module doc)."""
    u, yy, j0, base = _step_data(y, k0, n_pre)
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
    u, yy, j0, base = _step_data(y, k0, n_pre)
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
            q0 = np.clip(q0, ZERO_MIN * 1.01, ZERO_MAX_TS / Ts * 0.99)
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




def _oe_from(yy, j0, tpost, n, pairs, reals, q0, g0, w0, minimum_phase=False, Ts=None, max_nfev=600,
             p0=None, structure=None):
    npair, nreal = structure if structure is not None else (n // 2, n % 2)
    if p0 is None:
        npair, nreal = len(pairs), len(reals)
        if minimum_phase:  # log a = lo + (hi - lo) sigmoid(theta): bounded, unconstrained for "lm"
            log_lo, log_hi = math.log(ZERO_MIN), math.log(ZERO_MAX_TS / Ts)
            x = np.clip((np.log(q0) - log_lo) / (log_hi - log_lo), 1e-6, 1 - 1e-6)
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
            log_lo, log_hi = math.log(ZERO_MIN), math.log(ZERO_MAX_TS / Ts)
            a = np.exp(log_lo + (log_hi - log_lo) / (1 + np.exp(-np.clip(q, -50, 50))))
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


def check_method(method, option: str = "method") -> None:
    """PiezoUIOError unless ``method`` is one of METHODS (``option``: its name in the message)."""
    if method not in METHODS:
        raise PiezoUIOError(f"{option} must be 'auto', 'armax' or 'oe', got {method!r}")


def fit_step(y, k0: int, Ts: float, order: int = DEFAULT_ORDER, method: str = "auto",
             n_pre: int = 200, minimum_phase: bool = False) -> dict:
    """Both estimators on one transfer -> {"armax": TransferFit, "oe": TransferFit or None,
    "chosen": TransferFit, "reason": str}. method "auto" keeps the better simulation fit."""
    check_method(method)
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
