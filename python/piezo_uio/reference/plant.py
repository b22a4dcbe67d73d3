"""Independent numpy/scipy reference of the hysteresis and of the plant (the source of truth for tests).

Nothing here calls the compiled core (``piezo_uio._core``): the C++ step functions are tested against
these functions, so they are written to be clear and numerically clean rather than fast.

Conventions (docs/ARCHITECTURE.md, paper Eq. 1, 6, 7):

* play operator, threshold r >= 0:   s[k] = max(u[k] - r, min(u[k] + r, s[k-1])),  s[-1] = s0 (0 unless
  given); the first sample is updated.
* classical Prandtl-Ishlinskii operator: Gamma(u)[k] = sum_i w_i * play(u; r_i)[k] (r = 0 is the linear
  term), summed in hysteron order i = 0, 1, ...
* plant: v_ij[k] = Gamma_ij(U_j)[k] - s_ij F_j[k];  for each transfer D_ij (unit DC gain) an exact
  zero-order-hold discretisation x[k+1] = Ad x[k] + Bd v[k], out[k] = C x[k], x[0] = 0, so that
  delta[k] depends on v[0..k-1] only (delta[0] = 0);  y = D_yy[v_yy] + D_yz[v_yz],
  z = D_zy[v_zy] + D_zz[v_zz].

Numerical notes. The continuous coefficients reach 1e11, so a controllable-canonical realisation in s is
hopeless. Each transfer is realised in the scaled variable s~ = s / omega (omega = |den(0)/den[0]|^(1/n),
the geometric mean of the pole magnitudes), where the coefficients are O(1), then mapped back
(A = omega A~, B = omega B~), diagonally balanced (powers of two, exact) and discretised with the
matrix exponential of the augmented matrix (scipy.signal.cont2discrete, method "zoh"). ||A Ts|| is about
0.2 for the paper model, so expm is accurate to a few ulps. The tests check the result against an
independent high-precision (mpmath) partial-fraction computation of the exact ZOH response.

Exact ZOH helpers for hand-written models: ``step_response`` (the continuous step response, from the
residues of D computed with mpmath at 40 digits), the closed forms ``first_order_step`` and
``second_order_step``, and ``exact_zoh_response`` (the response at the sample instants to a
piecewise-constant input, by superposition of step responses: independent of any state space).
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from scipy import linalg

from piezo_uio.errors import ModelError, PiezoUIOError
from piezo_uio.model.conventions import TRANSFERS, input_index
from piezo_uio.model.model import Model

__all__ = [
    "play",
    "ReferencePI",
    "ReferencePlant",
    "major_loop",
    "loop_metrics",
    "discretise",
    "scaled_realisation",
    "step_response",
    "first_order_step",
    "second_order_step",
    "exact_zoh_response",
    "zoh_response_from_step",
]


# --------------------------------------------------------------------------------------------------
# Hysteresis
# --------------------------------------------------------------------------------------------------


def _as_input(u, name: str = "u") -> np.ndarray:
    a = np.asarray(u, dtype=np.float64)
    if a.ndim == 0:
        a = a.reshape(1)
    if a.ndim != 1:
        raise PiezoUIOError(f"{name}: expected a 1-D array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        k = int(np.flatnonzero(~np.isfinite(a))[0])
        raise PiezoUIOError(f"{name}[{k}]: non-finite input {float(a[k])!r}")
    return a


def play(u, r: float, s0: float = 0.0) -> np.ndarray:
    """Play operator (paper Eq. 6) of threshold ``r`` on the samples ``u`` (N,) -> (N,).

    s[k] = max(u[k] - r, min(u[k] + r, s[k-1])) with s[-1] = s0; the first sample is updated.
    """
    u = _as_input(u)
    r = float(r)
    if not np.isfinite(r) or r < 0.0:
        raise PiezoUIOError(f"play: threshold must be finite and >= 0, got {r!r}")
    s = float(s0)
    out = np.empty(u.shape[0])
    for k, x in enumerate(u.tolist()):
        s = max(x - r, min(x + r, s))
        out[k] = s
    return out


class ReferencePI:
    """Classical Prandtl-Ishlinskii operator Gamma(u) = sum_i w_i play(u; r_i) (paper Eq. 7).

    ``thresholds`` must be finite, >= 0 and strictly increasing; ``weights`` finite, of the same length
    (any signs). The play states are kept between calls of :meth:`run`; :meth:`reset` zeroes them.
    ``state`` (optional) gives the initial play outputs s_i[-1].
    """

    def __init__(self, thresholds: Sequence[float], weights: Sequence[float], state=None):
        r = np.array(thresholds, dtype=np.float64).reshape(-1)
        w = np.array(weights, dtype=np.float64).reshape(-1)
        if r.size == 0:
            raise ModelError("ReferencePI: no hysteron (thresholds is empty)")
        if r.shape != w.shape:
            raise ModelError(
                f"ReferencePI: thresholds ({r.size}) and weights ({w.size}) differ in length"
            )
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(w))):
            raise ModelError("ReferencePI: non-finite threshold or weight")
        if np.any(r < 0.0):
            raise ModelError("ReferencePI: negative threshold")
        if np.any(np.diff(r) <= 0.0):
            raise ModelError("ReferencePI: thresholds must be strictly increasing")
        r.setflags(write=False)
        w.setflags(write=False)
        self.thresholds = r
        self.weights = w
        self._initial = np.zeros_like(r) if state is None else np.array(state, dtype=np.float64)
        if self._initial.shape != r.shape:
            raise ModelError(f"ReferencePI: state must have shape {r.shape}")
        self.state = self._initial.copy()

    def __len__(self) -> int:
        return self.thresholds.size

    def reset(self) -> None:
        """Return the play states to their initial values (zero unless ``state`` was given)."""
        self.state = self._initial.copy()

    def plays(self, u) -> np.ndarray:
        """Play outputs (N, n) for the input samples ``u`` (N,); updates the states."""
        u = _as_input(u)
        out = np.empty((u.shape[0], self.thresholds.size))
        for i, r in enumerate(self.thresholds.tolist()):
            out[:, i] = play(u, r, self.state[i])
        if u.shape[0]:
            self.state = out[-1].copy()
        return out

    def run(self, u) -> np.ndarray:
        """Gamma(u) (N,) for the input samples ``u`` (N,); the states carry over to the next call."""
        s = self.plays(u)
        g = np.zeros(s.shape[0])
        for i, w in enumerate(self.weights.tolist()):  # sequential sum in hysteron order
            g += w * s[:, i]
        return g

    def output(self) -> float:
        """Gamma for the current states (the last output)."""
        return float(sum(w * s for w, s in zip(self.weights.tolist(), self.state.tolist())))

    def inverse(self) -> "ReferencePI":
        """The exact inverse operator (Kuhnen's formulas), itself a classical PI.

        For r_0 = 0 < r_1 < ... and partial sums W_i = w_0 + ... + w_i:
            w'_0 = 1 / w_0,   w'_i = -w_i / (W_i W_{i-1}),
            r'_i = sign(w_0) * sum_{j<=i} w_j (r_i - r_j)   (= |.|; strictly increasing),
            s'_i = W_i s_i + sum_{j>i} w_j s_j               (initial states, consistent with ours).
        Requires r_0 = 0 and all partial sums non-zero with the sign of w_0 (otherwise Gamma is not
        strictly monotone on some branch and has no inverse). A PI negative as a whole, P = -Q,
        has P^-1(y) = Q^-1(-y) = -Q^-1(y): the same formulas give it (its r' would come out negative
        without the sign(w_0) factor; its w' carry the sign). Zero states map to zero states.
        """
        r, w = self.thresholds, self.weights
        if r[0] != 0.0:
            raise ModelError(
                f"PI not invertible: the first threshold must be 0 (a linear term), got {float(r[0])!r}"
            )
        if w[0] == 0.0:
            raise ModelError("PI not invertible: the linear weight w_0 is 0")
        partial = np.cumsum(w)
        sgn = 1.0 if w[0] > 0.0 else -1.0
        bad = np.flatnonzero(sgn * partial <= 0.0)
        if bad.size:
            i = int(bad[0])
            raise ModelError(
                f"PI not invertible: partial sum w_0 + ... + w_{i} = {float(partial[i])!r} is zero or of "
                "the opposite sign to w_0 (the operator is not strictly monotone)"
            )
        n = r.size
        r_inv = np.empty(n)
        w_inv = np.empty(n)
        s_inv = np.empty(n)
        w_inv[0] = 1.0 / w[0]
        for i in range(n):
            r_inv[i] = sgn * float(np.sum(w[: i + 1] * (r[i] - r[: i + 1])))
            if i > 0:
                w_inv[i] = -w[i] / (partial[i] * partial[i - 1])
            s_inv[i] = partial[i] * self.state[i] + float(np.sum(w[i + 1 :] * self.state[i + 1 :]))
        r_inv[0] = 0.0
        return ReferencePI(r_inv, w_inv, state=s_inv)


def major_loop(thresholds, weights, amplitude: float, samples_per_period: int = 2000, periods: int = 2):
    """A sine u = A sin(2 pi k / Np) from rest, and Gamma(u). Returns (u, g), each (periods * Np + 1,).

    The PI is rate independent, so the number of samples per period changes nothing at the turning
    points (the 0.1 Hz of the paper's Fig. 3 is irrelevant to Gamma itself). The samples at multiples
    of Np/4 are set exactly to 0, +A, -A.
    """
    if samples_per_period % 4:
        raise PiezoUIOError("major_loop: samples_per_period must be a multiple of 4")
    n = periods * samples_per_period + 1
    k = np.arange(n)
    u = amplitude * np.sin(2.0 * np.pi * k / samples_per_period)
    q = samples_per_period // 4
    phase = k % samples_per_period
    u[phase == 0] = 0.0
    u[phase == 2 * q] = 0.0
    u[phase == q] = amplitude
    u[phase == 3 * q] = -amplitude
    return u, ReferencePI(thresholds, weights).run(u)


def loop_metrics(thresholds, weights, amplitude: float, samples_per_period: int = 2000) -> dict:
    """Figures of the periodic +-A loop of Gamma (second period of a sine started from rest).

    Returns {"amplitude", "peak_to_peak", "width", "hysteresis", "slope"}: width = Gamma on the
    descending branch at u = 0 minus Gamma on the ascending branch at u = 0; hysteresis = width /
    peak_to_peak (a fraction); slope = (Gamma(+A) - Gamma(-A)) / (2A), the line through the turning
    points (the static gain).
    """
    u, g = major_loop(thresholds, weights, amplitude, samples_per_period, periods=2)
    np_ = samples_per_period
    q = np_ // 4
    g_max = g[np_ + q]
    g_min = g[np_ + 3 * q]
    width = g[np_ + 2 * q] - g[2 * np_]
    ptp = g_max - g_min
    return {
        "amplitude": float(amplitude),
        "peak_to_peak": float(ptp),
        "width": float(width),
        "hysteresis": float(width / ptp) if ptp != 0.0 else float("nan"),
        "slope": float(ptp / (2.0 * amplitude)),
    }


# --------------------------------------------------------------------------------------------------
# Linear dynamics
# --------------------------------------------------------------------------------------------------


def _trim(num, den):
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=np.float64)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=np.float64)), "f")
    if den.size == 0:
        raise ModelError("transfer: den is zero")
    if num.size == 0:
        num = np.zeros(1)
    if num.size >= den.size:
        raise ModelError("transfer: not strictly proper (deg num >= deg den)")
    return num / den[0], den / den[0]


def scaled_realisation(num, den):
    """A well-conditioned continuous state space (A, B, C) of a strictly proper num/den.

    Controllable canonical form of D(omega s~) (O(1) coefficients), A = omega A~, B = omega B~, then
    diagonal balancing (exact powers of two). Returns float64 arrays A (n, n), B (n, 1), C (1, n).
    """
    num, den = _trim(num, den)
    n = den.size - 1
    omega = abs(den[-1]) ** (1.0 / n) if den[-1] != 0.0 else 1.0
    scale = omega ** -np.arange(n + 1)  # coefficient of s^(n-k) in den(omega s~) / omega^n
    den_s = den * scale
    num_s = np.concatenate([np.zeros(n + 1 - num.size), num]) * scale
    # controllable canonical form of num_s / den_s (den_s monic)
    a_t = np.zeros((n, n))
    a_t[0, :] = -den_s[1:]
    a_t[1:, :-1] = np.eye(n - 1)
    b_t = np.zeros((n, 1))
    b_t[0, 0] = 1.0
    c_t = num_s[1:].reshape(1, n)  # strictly proper: num_s[0] == 0
    A = omega * a_t
    B = omega * b_t
    C = c_t.copy()
    _, (d, _) = linalg.matrix_balance(A, permute=False, separate=True)
    A = A * d[None, :] / d[:, None]
    B = B / d[:, None]
    C = C * d[None, :]
    return A, B, C


def discretise(num, den, dt: float):
    """Exact ZOH discretisation of num/den at ``dt``: (Ad (n, n), Bd (n, 1), C (1, n))."""
    A, B, C = scaled_realisation(num, den)
    from scipy import signal  # (here: scipy.signal takes ~1 s to import)

    ad, bd, cd, _, _ = signal.cont2discrete((A, B, C, np.zeros((1, 1))), dt, method="zoh")
    return np.asarray(ad), np.asarray(bd), np.asarray(cd)


class ReferencePlant:
    """The plant of Eq. 1 for a :class:`~piezo_uio.model.model.Model`, one ZOH discretisation per transfer.

    ``simulate(U (N, 2), F (N, 2) or None) -> delta (N, 2)`` = [y, z] in um, from rest (PI states 0,
    x = 0) unless ``reset=False`` (then it continues from the end of the previous call).
    ``gamma(U) -> g (N, 4)`` = [Gamma_yy(Uy), Gamma_yz(Uz), Gamma_zy(Uy), Gamma_zz(Uz)] from rest.
    Attributes: ``blocks[key] = (Ad, Bd, C)`` per transfer, ``E`` (4, 2).
    """

    def __init__(self, model: Model):
        self.model = model
        self.sample_time = float(model.sample_time)
        self.blocks = {
            key: discretise(model.dynamics[key].num, model.dynamics[key].den, self.sample_time)
            for key in TRANSFERS
        }
        self.E = np.asarray(model.force_input_matrix, dtype=np.float64)
        self.reset()

    def _new_pis(self):
        from piezo_uio.hysteresis.front_end import build_operator
        from piezo_uio.model.hysteresis_params import is_classical_pi

        # a classical PI through ReferencePI; every other kind (and creep) through piezo_uio.hysteresis
        return {
            key: (ReferencePI(p.thresholds, p.weights) if is_classical_pi(p)
                  else build_operator(p, self.sample_time, f"hysteresis.{key}"))
            for key, p in self.model.hysteresis.items()
        }

    def reset(self) -> None:
        self._pis = self._new_pis()
        self._x = {key: np.zeros(self.blocks[key][0].shape[0]) for key in TRANSFERS}

    def gamma(self, U, *, _pis=None) -> np.ndarray:
        """g (N, 4) for voltages U (N, 2) [V], PI states from rest."""
        U = _as_2col(U, "U")
        pis = self._new_pis() if _pis is None else _pis
        g = np.empty((U.shape[0], 4))
        for t, key in enumerate(TRANSFERS):
            g[:, t] = pis[key].run(U[:, input_index(key)])
        return g

    def inputs(self, U, F=None, *, _pis=None) -> np.ndarray:
        """v = g + E F (N, 4): the inputs of the four D_ij."""
        U = _as_2col(U, "U")
        g = self.gamma(U, _pis=_pis)
        if F is None:
            return g
        F = _as_2col(F, "F")
        if F.shape != U.shape:
            raise PiezoUIOError(f"F: shape {F.shape} differs from U {U.shape}")
        v = g.copy()
        for t, key in enumerate(TRANSFERS):
            v[:, t] = g[:, t] + self.E[t, input_index(key)] * F[:, input_index(key)]
        return v

    def simulate(self, U, F=None, *, reset: bool = True) -> np.ndarray:
        """delta (N, 2) = [y, z] [um] for U (N, 2) [V] and F (N, 2) [mN] (None: no force)."""
        if reset:
            self.reset()
        v = self.inputs(U, F, _pis=self._pis)
        delta = np.zeros((v.shape[0], 2))
        for t, key in enumerate(TRANSFERS):
            ad, bd, c = self.blocks[key]
            out, self._x[key] = _lti_run(ad, bd[:, 0], c[0], v[:, t], self._x[key])
            row = 0 if key[0] == "y" else 1
            delta[:, row] += out  # y = D_yy part + D_yz part (in that order), z likewise
        return delta


def _as_2col(a, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2:
        raise PiezoUIOError(f"{name}: expected shape (N, 2), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise PiezoUIOError(f"{name}: non-finite value")
    return a


def _lti_run(ad, bd, c, v, x0):
    """out[k] = c x[k]; x[k+1] = ad x[k] + bd v[k]; x[0] = x0. Returns (out (N,), x[N])."""
    x = np.array(x0, dtype=np.float64)
    out = np.empty(v.shape[0])
    for k, vk in enumerate(v.tolist()):
        out[k] = c @ x
        x = ad @ x + bd * vk
    return out, x


# --------------------------------------------------------------------------------------------------
# Exact (high-precision, state-space-free) responses for testing
# --------------------------------------------------------------------------------------------------


def _mp_polyval(coeffs, x):
    """Horner evaluation of descending-power coefficients (mpmath's own polyval warns about the
    descending order from mpmath 1.4 on and takes no ``asc`` before it)."""
    acc = 0
    for c in coeffs:
        acc = acc * x + c
    return acc


def _mp_polyroots(coeffs, **kw):
    """mpmath.polyroots of descending-power coefficients, on every mpmath version."""
    import mpmath

    try:
        return mpmath.polyroots(coeffs[::-1], asc=True, **kw)
    except TypeError:  # mpmath < 1.4: no ``asc``, descending order
        return mpmath.polyroots(coeffs, **kw)


def _residues(num, den, dps: int):
    import mpmath

    num, den = _trim(num, den)
    with mpmath.workdps(dps):
        d = [mpmath.mpf(float(c)) for c in den]
        nm = [mpmath.mpf(float(c)) for c in num]
        poles = _mp_polyroots(d, maxsteps=200, extraprec=4 * dps)
        dd = [c * (len(d) - 1 - i) for i, c in enumerate(d[:-1])]  # derivative of den
        res = []
        for i, p in enumerate(poles):
            for q in poles[:i]:
                if abs(p - q) <= mpmath.mpf(10) ** (-dps // 3) * max(abs(p), 1):
                    raise ModelError("exact response: repeated poles are not supported")
            res.append(_mp_polyval(nm, p) / _mp_polyval(dd, p))
        return poles, res


def step_response(num, den, t, dps: int = 40) -> np.ndarray:
    """Continuous unit-step response of num/den (stable, strictly proper, distinct poles) at times t.

    y(t) = D(0) + sum_k c_k / p_k e^{p_k t} (c_k the residues at the poles p_k), evaluated with
    mpmath at ``dps`` digits, then rounded to float64.
    """
    import mpmath

    t = np.atleast_1d(np.asarray(t, dtype=np.float64))
    poles, res = _residues(num, den, dps)
    with mpmath.workdps(dps):
        out = np.empty(t.shape[0])
        for m, tm in enumerate(t.tolist()):
            tm = mpmath.mpf(tm)
            acc = mpmath.mpf(0)
            for p, c in zip(poles, res):
                acc += c / p * (mpmath.exp(p * tm) - 1)
            out[m] = float(mpmath.re(acc))
    return out


def first_order_step(a: float, t) -> np.ndarray:
    """Step response of a / (s + a): 1 - exp(-a t)."""
    t = np.asarray(t, dtype=np.float64)
    return -np.expm1(-a * t)


def second_order_step(wn: float, zeta: float, t) -> np.ndarray:
    """Step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), 0 < zeta < 1:
    1 - exp(-zeta wn t) (cos(wd t) + zeta / sqrt(1 - zeta^2) sin(wd t)), wd = wn sqrt(1 - zeta^2)."""
    t = np.asarray(t, dtype=np.float64)
    if not 0.0 < zeta < 1.0:
        raise PiezoUIOError("second_order_step: needs 0 < zeta < 1")
    wd = wn * np.sqrt(1.0 - zeta * zeta)
    return 1.0 - np.exp(-zeta * wn * t) * (
        np.cos(wd * t) + zeta / np.sqrt(1.0 - zeta * zeta) * np.sin(wd * t)
    )


def zoh_response_from_step(step: Callable[[np.ndarray], np.ndarray], v, dt: float) -> np.ndarray:
    """Exact response at t_k = k dt to the piecewise-constant input v (v[m] on [t_m, t_m+1)).

    Superposition of steps: out[k] = sum_{m<k} (v[m] - v[m-1]) S((k - m) dt), v[-1] = 0, S the
    continuous step response (S(0) = 0 for a strictly proper D). No state space involved.
    """
    v = _as_input(v, "v")
    n = v.shape[0]
    s = np.asarray(step(np.arange(n) * dt), dtype=np.float64)
    dv = np.diff(v, prepend=0.0)
    return np.convolve(dv, s)[:n]


def exact_zoh_response(num, den, v, dt: float, dps: int = 40) -> np.ndarray:
    """Exact ZOH response of num/den to the samples v at t_k = k dt (out[0] = 0), via mpmath residues."""
    return zoh_response_from_step(lambda t: step_response(num, den, t, dps), v, dt)
