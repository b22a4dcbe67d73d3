"""A lab-like simulator of the 2-DoF piezo cantilever, deliberately *outside* the model class.

It stands in for the lab in tests and in the demo: :func:`write_lab_logs` writes the six calibration logs
that ``piezo-uio identify`` needs and three validation logs with a reference force, as CSV.
:func:`end_to_end` calibrates on them, designs the default observer and estimates the validation logs.

The plant (:class:`LabPlant`, defaults in :data:`LAB_DEFAULTS`), what differs from the model class:

* **hysteresis**, per transfer, instead of a 15-hysteron Prandtl-Ishlinskii: ``v_ij = k_ij [(1 - l)
  P_ij(U_j) + l Pr_ij(U_j)] + c2_ij U_j^2``, then creep. P is a continuous-density PI (121 thresholds
  0..12 V, density c exp(-r / rho)); Pr a continuous Preisach operator (:class:`EverettPreisach`,
  memory curve of dominant extrema, Everett function tabulated on 500 x 500 cells of +-12.5 V) with a
  non-separable, asymmetric density ``exp(-r / r0) exp(-(c - c0 - c1 r)^2 / (2 (s0 + s1 r)^2))`` in
  half-width r and centre c of the relays (loops shifted and skewed differently for every width), so
  the hysteresis has return-point memory and wiping-out (every Preisach operator has) but no classical
  PI can represent it; l = 10 %; a quadratic asymmetry c2 no classical PI has either. k_ij makes the
  slope of the +-10 V loop the paper model's static gain; about 17 % (direct) and 8 % (cross) loop
  width at 0 V on a 7 V loop. A 15-hysteron PI fitted to a 7 V decaying sine misses it by ~1.0-1.2 um
  RMS, ~2-3 um max.
* **creep** (:func:`log_creep`): after the hysteresis, 16 first-order modes with time constants
  log-spaced from 3 ms to 30 s and equal gains, 2.5 % in all: a logarithmic-like creep of ~0.6 % of
  a step per decade of time (not the model's creep operator: other and many more time constants);
* **dynamics**: the paper model's D_ij with every resonance 1.5 % higher, its damping 25 % higher and
  every real pole 8 % lower (unit DC gain kept); compliance ``[[0.84, 0.035], [0.024, 1.06]]`` um/mN
  (the paper model's is [[0.80, 0.03], [0.02, 1.00]]);
* **displacement sensor**: a 2nd-order Butterworth low-pass at 1.5 kHz (in series with every D_ij, so the
  true transfers are of order 5), 5 nm RMS white noise, 16-bit quantisation over +-100 um (3.05 nm,
  quantisation noise 0.9 nm RMS, below the 5 nm noise). The range covers every log written here: the
  +6 -> -6 V steps of the null-force validation log ring up to 79 um on y (the 0.5 kHz resonance,
  about 60 % overshoot over the 12 V swing). An earlier +-50 um range clipped 530 y and 271 z samples
  of that log, and the clipped ringing alone made the y null-force error 1.5 mN (0.33 mN without
  clipping, same identified model and observer). A saturated reading carries no information the
  model can invert, so :meth:`LabPlant.simulate` returns the clipped samples and :func:`end_to_end`
  reports them;
* **force sensor**: the applied force plus 0.01 mN RMS white noise (a separate sensor).

Sampling: Ts = 50 us (the paper's), voltages and forces held over each sample (zero-order hold), the plant
discretised exactly (ZOH) and run with second-order sections (scipy.signal.sosfilt).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import scipy.signal

from piezo_uio.identification.checks import LOG_LABELS, LOG_NAMES
from piezo_uio.model.conventions import TRANSFERS, input_index, output_index

#: the file names of the calibration logs: the excitation profiles' and identify's words (quasistatic_y.csv
#: for --quasistatic-y)
LOG_FILES = {k: LOG_LABELS[k].replace("-", "_") for k in LOG_NAMES}

__all__ = ["LOG_FILES", "LAB_DEFAULTS", "LabPlant", "EverettPreisach", "log_creep", "calibration_signals",
           "validation_signals", "write_lab_logs", "end_to_end", "LOG_NAMES", "VALIDATION_NAMES"]

#: The plant's parameters (see the module doc).
LAB_DEFAULTS = {
    "sample_time": 5e-05,
    "freq_scale": 1.015,
    "damping_scale": 1.25,
    "real_pole_scale": 0.92,
    "compliance": [[0.84, 0.035], [0.024, 1.06]],
    # hysteresis per transfer: a continuous-density PI (c, rho) [1, V] mixed with a continuous
    # Preisach operator of non-separable, asymmetric density (r0, c0, c1, s0, s1) [V, V, 1, V, 1]
    # (EverettPreisach: mu = exp(-r / r0) exp(-(c - c0 - c1 r)^2 / (2 (s0 + s1 r)^2))) in the
    # proportion preisach_share, plus a quadratic asymmetry c2 [um/V^2]
    "density": {"yy": (0.22, 4.0), "yz": (0.04, 4.0), "zy": (0.04, 4.0), "zz": (0.22, 4.0)},
    "preisach": {"yy": (1.0, 0.3, 0.15, 1.2, 0.35), "yz": (1.0, -0.3, 0.1, 1.5, 0.3),
                 "zy": (1.0, 0.3, -0.1, 1.5, 0.3), "zz": (1.2, -0.4, 0.2, 1.0, 0.4)},
    "preisach_share": {"yy": 0.1, "yz": 0.1, "zy": 0.1, "zz": 0.1},
    "quadratic": {"yy": 0.003, "yz": 0.0, "zy": 0.0, "zz": 0.002},
    # creep after voltage changes: log-spaced first-order modes (log_creep) over the hysteresis output,
    # (relative gain, tau_min [s], tau_max [s], modes): about gain / 4 per decade of time
    "creep": (0.025, 0.003, 30.0, 16),
    "sensor_cutoff_hz": 1500.0,
    "sensor_order": 2,
    "noise_rms": 0.005,  # [um]
    "adc_bits": 16,
    "adc_range": 100.0,  # [um], +-: covers the 79 um peak of the null-force log (module doc)
    "force_noise_rms": 0.01,  # [mN]
}

#: the validation logs: each experiment from the demagnetised state, then the same experiment after an
#: earlier excursion the log does not contain (a remanent start, as a lab records it)
DEMAGNETISED_NAMES = ("null_force", "pushes", "combined")
REMANENT_NAMES = tuple(f"{n}_remanent" for n in DEMAGNETISED_NAMES)
VALIDATION_NAMES = DEMAGNETISED_NAMES + REMANENT_NAMES
#: [V] the earlier excursion of a remanent start (Uy, Uz): raised-cosine ramps 0 -> level -> 0 of
#: REMANENT_RAMP_S each, then REMANENT_REST_S at 0 V before the log begins
REMANENT_LEVELS = (4.0, -3.0)
REMANENT_RAMP_S = 0.2
REMANENT_REST_S = 0.5


# --------------------------------------------------------------------------------------------------
# A continuous Preisach operator (memory curve of dominant extrema, tabulated Everett function)
# --------------------------------------------------------------------------------------------------


class EverettPreisach:
    """A continuous Preisach operator with the density mu(alpha, beta) tabulated on a fine grid and its
    Everett function E(a, b) = integral of mu over {b <= beta <= alpha <= a} interpolated bilinearly
    (so the operator has a continuous, non-separable density: not a discrete model of N cells).

    Evaluated with the memory curve (Mayergoyz): the alternating dominant extrema e_0 = lower bound,
    e_1 (max), e_2 (min), ... ; the output is sum_k (+E(e_k, e_k-1) for a maximum, -E(e_k-1, e_k) for a
    minimum), the last entry being the current input; an input beyond an older extremum wipes that
    pair out (return-point memory, wiping-out). Starts demagnetised: the memory of a decaying sine of
    ``demag_steps`` turns from the bound to 0 (a staircase along alpha = -beta), output 0 there.
    ``density(r, c)`` takes the half-width r = (alpha - beta) / 2 >= 0 and centre c = (alpha + beta) / 2.
    """

    def __init__(self, density: Callable, bound: float = 12.5, cells: int = 500, demag_steps: int = 400):
        self.bound = float(bound)
        x = np.linspace(-bound, bound, cells + 1)
        h = x[1] - x[0]
        xc = 0.5 * (x[:-1] + x[1:])
        A, Bt = np.meshgrid(xc, xc, indexing="ij")  # alpha index i, beta index j
        mu = np.where(A >= Bt, density(np.maximum(0.5 * (A - Bt), 0.0), 0.5 * (A + Bt)), 0.0) * h * h
        # Q[i, j] = sum over cells alpha < x[i], beta >= x[j] (alpha >= beta): E at grid nodes
        Q = np.zeros((cells + 1, cells + 1))
        Q[1:, :-1] = np.cumsum(np.cumsum(mu[:, ::-1], axis=1)[:, ::-1], axis=0)
        self.x, self.h, self.Q = x, h, Q
        self._Qlist = Q.tolist()
        self.demag_steps = int(demag_steps)
        self.reset()

    def everett(self, a, b) -> np.ndarray:
        """E(a, b) for a >= b (bilinear in the node table; clipped to the bound)."""
        a = np.clip(np.asarray(a, float), -self.bound, self.bound)
        b = np.clip(np.asarray(b, float), -self.bound, self.bound)
        fa = (a + self.bound) / self.h
        fb = (b + self.bound) / self.h
        n = self.x.size - 1
        ia = np.clip(np.floor(fa).astype(int), 0, n - 1)
        ib = np.clip(np.floor(fb).astype(int), 0, n - 1)
        ta, tb = fa - ia, fb - ib
        Q = self.Q
        return ((1 - ta) * (1 - tb) * Q[ia, ib] + ta * (1 - tb) * Q[ia + 1, ib]
                + (1 - ta) * tb * Q[ia, ib + 1] + ta * tb * Q[ia + 1, ib + 1])

    def _everett1(self, a: float, b: float) -> float:
        """:meth:`everett` of one pair, in Python floats (the same operations in the same order, so the
        same value: a reversal calls it once, and numpy's per-call cost is 100 times the arithmetic)."""
        B, h = self.bound, self.h
        a, b = min(max(a, -B), B), min(max(b, -B), B)
        fa, fb = (a + B) / h, (b + B) / h
        if fa != fa or fb != fb:  # NaN (numpy's version gives NaN too)
            return math.nan
        n = self.x.size - 1
        ia, ib = min(max(math.floor(fa), 0), n - 1), min(max(math.floor(fb), 0), n - 1)
        ta, tb = fa - ia, fb - ib
        Q = self._Qlist
        return ((1 - ta) * (1 - tb) * Q[ia][ib] + ta * (1 - tb) * Q[ia + 1][ib]
                + (1 - ta) * tb * Q[ia][ib + 1] + ta * tb * Q[ia + 1][ib + 1])

    def _term(self, ext, k) -> float:
        return self._everett1(ext[k], ext[k - 1]) if k % 2 else -self._everett1(ext[k - 1], ext[k])

    def reset(self) -> None:
        B, K = self.bound, self.demag_steps
        ext = [-B]
        for k in range(K):
            a = B * (1 - k / K)
            ext += [a, -a + 0.5 * B / K]
        ext.append(0.0)  # rising to 0 from the last minimum
        self.ext = ext
        # cum[k] = sum of the terms of the frozen entries 1..k
        terms = [self._term(ext, k) for k in range(1, len(ext))]
        self.cum = [0.0] + np.cumsum(terms[:-1]).tolist()
        self.f0 = float(np.sum(terms))

    def run(self, u) -> np.ndarray:
        """Output (N,) for u (N,) (state kept between calls), relative to the demagnetised state."""
        u = np.clip(np.asarray(u, float), -self.bound, self.bound)
        ext, cum = self.ext, self.cum
        C = np.empty(u.size)
        P = np.empty(u.size)
        S = np.empty(u.size)
        for k, x in enumerate(u.tolist()):
            n = len(ext) - 1
            rising = n % 2 == 1
            if (rising and x < ext[n]) or (not rising and x > ext[n]):
                cum.append(cum[n - 1] + self._term(ext, n))  # a reversal freezes the extremum ext[n]
                ext.append(x)
                rising = not rising
                n += 1
            else:
                ext[n] = x
            # wiping-out: beyond an older extremum of the same kind, that pair is forgotten (also right
            # after a reversal: one sample of a voltage step may jump past older extrema)
            while n >= 3 and ((rising and x >= ext[n - 2]) or (not rising and x <= ext[n - 2])):
                del ext[n - 2:n]
                del cum[n - 2:]
                n -= 2
            C[k], P[k], S[k] = cum[len(ext) - 2], ext[-2], 1.0 if rising else -1.0
        last = np.where(S > 0, self.everett(u, P), -self.everett(P, u))
        return C + last - self.f0


def log_creep(v, Ts: float, gain: float, tau_min: float, tau_max: float, modes: int = 12) -> np.ndarray:
    """Logarithmic-like creep: v + gain * mean_m z_m, z_m first-order lags of v with ``modes`` time
    constants log-spaced in [tau_min, tau_max] (a step creeps by about gain / modes per mode, i.e.
    evenly per decade of time). Not the model's creep operator: other time constants and many more."""
    taus = np.geomspace(tau_min, tau_max, modes)
    out = np.array(v, float)
    for tau in taus:
        a = math.exp(-Ts / tau)
        out += gain / modes * scipy.signal.lfilter([1 - a], [1, -a], v, axis=0)
    return out


# --------------------------------------------------------------------------------------------------
# The plant
# --------------------------------------------------------------------------------------------------


def _perturbed(num, den, freq_scale, damping_scale, real_scale):
    poles = np.roots(den)
    new = []
    for p in poles:
        if abs(p.imag) > 1e-9 * abs(p):
            wn = abs(p) * freq_scale
            z = min(-p.real / abs(p) * damping_scale, 0.99)
            new.append(complex(-z * wn, math.copysign(wn * math.sqrt(1 - z * z), p.imag)))
        else:
            new.append(p.real * real_scale)
    den2 = np.real(np.poly(new))
    num2 = np.asarray(num, float) * (den2[-1] / num[-1])  # unit DC gain
    return num2, den2


def _zoh_sos(zeros, poles, Ts):
    """Exact ZOH discretisation of the unit-DC-gain, strictly proper G(s) = k prod(s - z) / prod(s - p)
    (distinct poles), in second-order sections, computed pole by pole (no polynomial in s is formed):
    R_i = residue at p_i, z_i = exp(p_i Ts), H(z) = sum R_i (z_i - 1) / p_i / (z - z_i)."""
    zeros = np.asarray(zeros, complex)
    poles = np.asarray(poles, complex)
    k = np.prod(-poles).real / np.prod(-zeros).real if zeros.size else np.prod(-poles).real
    R = np.array([k * np.prod(p - zeros) / np.prod(p - np.delete(poles, i)) for i, p in enumerate(poles)])
    zp = np.exp(poles * Ts)
    rho = R * (zp - 1.0) / poles
    b = np.zeros(poles.size, complex)
    for i in range(poles.size):
        b += rho[i] * np.poly(np.delete(zp, i))
    b = np.real(b)
    b = np.trim_zeros(b, "f")
    # zpk2sos pads the missing zero with one at the origin (z H): the caller delays by one sample
    return scipy.signal.zpk2sos(np.roots(b), zp, b[0])


def _zoh_run(sos, v):
    """H(z) v with H from :func:`_zoh_sos` (delta[k] depends on v up to k-1)."""
    out = np.zeros(v.size)
    out[1:] = scipy.signal.sosfilt(sos, v)[:-1]
    return out


@dataclass
class LabPlant:
    """The lab-like plant. ``simulate(U, F, seed) -> dict(delta (measured), delta_true, F_meas, v,
    saturated)``; ``saturated`` (N, 2) bool marks the samples clipped at the ADC's range."""

    params: dict = field(default_factory=lambda: dict(LAB_DEFAULTS))

    def __post_init__(self):
        from piezo_uio.model.paper import paper_model

        p = {**LAB_DEFAULTS, **self.params}
        self.params = p
        base = paper_model()
        self.gains = dict(base.normalisation)  # static gains of Eq. 5 [um/V]
        self.sample_time = float(p["sample_time"])
        self.compliance = np.asarray(p["compliance"], float)
        wc = 2 * math.pi * p["sensor_cutoff_hz"]
        _, sp, _ = scipy.signal.butter(p["sensor_order"], wc, analog=True, output="zpk")
        self.transfers, self.sos = {}, {}
        for key in TRANSFERS:
            num, den = _perturbed(base.dynamics[key].num, base.dynamics[key].den, p["freq_scale"],
                                  p["damping_scale"], p["real_pole_scale"])
            self.transfers[key] = (num, den)
            self.sos[key] = _zoh_sos(np.roots(num), np.r_[np.roots(den), sp], self.sample_time)
        # gains: slope of the +-10 V loop (turning points) equal to the static gain of Eq. 5
        self.k = {}
        uu = np.r_[np.linspace(0, 10, 2001), np.linspace(10, -10, 4001)[1:], np.linspace(-10, 10, 4001)[1:]]
        for key in TRANSFERS:
            self.k[key] = 1.0
            x = self._unit_hysteresis(key, uu)
            self.k[key] = self.gains[key] / ((x[-1] - x[6000]) / 20.0)

    def _preisach(self, key) -> "EverettPreisach":
        cache = self.__dict__.setdefault("_pr", {})
        if key not in cache:
            r0, c0, c1, s0, s1 = self.params["preisach"][key]

            def dens(r, c):
                return np.exp(-r / r0) * np.exp(-((c - c0 - c1 * r) ** 2) / (2 * (s0 + s1 * r) ** 2))

            op = EverettPreisach(dens)
            # unit slope over the +-10 V loop (turning points)
            uu = np.r_[np.linspace(0, 10, 401), np.linspace(10, -10, 801)[1:], np.linspace(-10, 10, 801)[1:]]
            x = op.run(uu)
            op.scale = 20.0 / (x[-1] - x[1200])
            cache[key] = op
        op = cache[key]
        op.reset()
        return op

    def _unit_hysteresis(self, key, u):
        from piezo_uio import _core

        p = self.params
        c, rho = p["density"][key]
        r = np.linspace(0.0, 12.0, 121)
        w = np.r_[1.0, c * np.exp(-r[1:] / rho) * (r[1] - r[0])]
        u = np.ascontiguousarray(u, float)
        pi = _core.PrandtlIshlinskii(r, w).run(u)
        op = self._preisach(key)
        pr = op.scale * op.run(u)
        lam = p["preisach_share"][key]
        return self.k[key] * ((1 - lam) * pi / np.sum(w) + lam * pr)

    def hysteresis(self, U) -> np.ndarray:
        """v0 (N, 4): the hysteretic (voltage) inputs of the four D_ij, TRANSFERS order [um]."""
        U = np.asarray(U, float)
        out = np.empty((U.shape[0], 4))
        for t, key in enumerate(TRANSFERS):
            u = U[:, input_index(key)]
            out[:, t] = self._unit_hysteresis(key, u) + self.params["quadratic"][key] * u ** 2
        gain, tmin, tmax, modes = self.params["creep"]
        if gain:
            out = log_creep(out, self.sample_time, gain, tmin, tmax, int(modes))
        return out

    def simulate(self, U, F=None, seed: int = 0, history=None) -> dict:
        """``history`` (M, 2): voltages played before the log at zero force and not recorded (the
        log then starts in the state they leave: a remanent start)."""
        U = np.asarray(U, float)
        F = np.zeros_like(U) if F is None else np.asarray(F, float)
        if history is not None:
            H = np.asarray(history, float).reshape(-1, 2)
            out = self.simulate(np.r_[H, U], np.r_[np.zeros_like(H), F], seed=seed)
            return {k: v[H.shape[0]:] for k, v in out.items()}
        v = self.hysteresis(U)
        d = np.zeros((U.shape[0], 2))
        for t, key in enumerate(TRANSFERS):
            i, j = output_index(key), input_index(key)
            vt = v[:, t] - self.compliance[i, j] * F[:, j]
            d[:, i] += _zoh_run(self.sos[key], vt)
        rng = np.random.default_rng(seed)
        p = self.params
        noisy = d + p["noise_rms"] * rng.standard_normal(d.shape)
        lsb = 2 * p["adc_range"] / 2 ** p["adc_bits"]
        code = np.round(noisy / lsb) * lsb
        meas = np.clip(code, -p["adc_range"], p["adc_range"] - lsb)
        F_meas = F + p["force_noise_rms"] * rng.standard_normal(F.shape)
        return {"delta": meas, "delta_true": d, "F_meas": F_meas, "v": v, "saturated": meas != code}


# --------------------------------------------------------------------------------------------------
# Experiments
# --------------------------------------------------------------------------------------------------


def _ramp(t, t0, rise):
    a = np.clip((t - t0) / rise, 0.0, 1.0)
    return 0.5 * (1 - np.cos(math.pi * a))


def _staircase(t, levels, start=0.05, rise=0.1, hold=0.15):
    """Raised-cosine ramps between successive levels, each held ``hold`` s."""
    f = np.zeros_like(t)
    prev, t0 = 0.0, start
    for lv in levels:
        f += (lv - prev) * _ramp(t, t0, rise)
        prev, t0 = lv, t0 + rise + hold
    return f


def calibration_signals(Ts: float, step_amplitude=5.0, sine_amplitude=7.0, sine_frequency=0.2,
                        sine_periods=5.0, hold=1.0, push_levels=(5.0, 10.0, 15.0, 7.5, 0.0)) -> dict:
    """{name: (U (N, 2), F (N, 2) or None)} of the six calibration experiments, following the
    recommended protocol of :mod:`piezo_uio.identification.excitation` (docs/calibration.md): the "sine" logs are the
    quasi-static excitation (held steps for creep, then a decaying-amplitude sine of ``sine_periods``
    periods at ``sine_frequency`` Hz from ``sine_amplitude`` V to rest)."""
    from piezo_uio.identification.excitation import push_profile, quasistatic_profile, step_profile

    out = {}
    for j, ax in enumerate("yz"):
        s = step_profile(Ts, step_amplitude)
        U = np.zeros((s.size, 2))
        U[:, j] = s
        out[f"step_{ax}"] = (U, None)
        u = quasistatic_profile(Ts, sine_amplitude, sine_frequency, sine_periods, hold)
        U = np.zeros((u.size, 2))
        U[:, j] = u
        out[f"sine_{ax}"] = (U, None)
        _, f = push_profile(Ts, push_levels)
        F = np.zeros((f.size, 2))
        F[:, j] = f
        out[f"push_{ax}"] = (np.zeros_like(F), F)
    return out


def validation_signals(Ts: float) -> dict:
    """{name: (U, F, step_times)}: null force under steps up to +-6 V, pushes on both axes, voltage sines
    and pushes together."""
    from piezo_uio.sim.scenarios import fig5_null_force, fig6_pushes

    nf = fig5_null_force(Ts, level=6.0)
    pu = fig6_pushes(Ts)
    t = np.arange(int(round(2.0 / Ts))) * Ts
    U = np.column_stack([3.0 * np.sin(2 * math.pi * 2.0 * t), 2.5 * np.sin(2 * math.pi * 1.3 * t + 0.5)])
    U *= _ramp(t, 0.0, 0.2)[:, None]
    F = np.column_stack([_staircase(t, (8.0, 4.0, 0.0), start=0.3, rise=0.2, hold=0.2),
                         _staircase(t, (6.0, 0.0), start=0.6, rise=0.25, hold=0.3)])
    return {"null_force": (nf["U"], nf["F"], list(nf["step_times"])),
            "pushes": (pu["U"], pu["F"], []),
            "combined": (U, F, [])}


def remanent_history(Ts: float, levels=REMANENT_LEVELS) -> np.ndarray:
    """(M, 2) [V]: the earlier excursion of a remanent start: on each input a raised-cosine ramp to its
    level and back (REMANENT_RAMP_S each), then REMANENT_REST_S at rest."""
    t = np.arange(int(round((2 * REMANENT_RAMP_S + REMANENT_REST_S) / Ts))) * Ts
    up = _ramp(t, 0.0, REMANENT_RAMP_S) - _ramp(t, REMANENT_RAMP_S, REMANENT_RAMP_S)
    return np.column_stack([levels[0] * up, levels[1] * up])


def write_lab_logs(out_dir, seed: int = 0, plant: LabPlant | None = None, digits: int | None = 10,
                   **signal_options) -> dict:
    """Write the six calibration logs and the validation logs as CSV into ``out_dir``.

    Returns {name: path} for LOG_NAMES + VALIDATION_NAMES; the number of samples clipped at the ADC
    range per log and axis is in ``write_lab_logs.last_saturated`` ({name: [y, z]}) and, when not zero,
    in a comment of the log. Step and sine logs have no force columns
    (no sensor attached); push and validation logs carry Fy, Fz from the force sensor. The validation
    logs' voltage step times are written as a ``# step_times: ...`` comment. ``signal_options`` go to
    :func:`calibration_signals` (e.g. sine_frequency, sine_periods for shorter logs).
    """
    from piezo_uio.logs import write_csv_atomic

    plant = LabPlant() if plant is None else plant
    Ts = plant.sample_time
    os.makedirs(out_dir, exist_ok=True)
    paths = {}
    todo = [(k, U, F, None) for k, (U, F) in calibration_signals(Ts, **signal_options).items()]
    val = validation_signals(Ts)
    todo += [(k, U, F, st) for k, (U, F, st) in val.items()]
    todo += [(f"{k}_remanent", U, F, st) for k, (U, F, st) in val.items()]
    history = remanent_history(Ts)
    saturated = {}
    for i, (name, U, F, steps) in enumerate(todo):
        sim = plant.simulate(U, F, seed=seed * 1000 + i, history=history if name in REMANENT_NAMES else None)
        saturated[name] = sim["saturated"].sum(axis=0).astype(int).tolist()
        t = np.arange(U.shape[0]) * Ts
        cols = [t, U[:, 0], U[:, 1], sim["delta"][:, 0], sim["delta"][:, 1]]
        header = ["t", "Uy", "Uz", "y", "z"]
        if F is not None:
            cols += [sim["F_meas"][:, 0], sim["F_meas"][:, 1]]
            header += ["Fy", "Fz"]
        comments = ["piezo_uio.sim.labsim: lab-like plant (Preisach-type hysteresis, creep, perturbed D, 1.5 kHz sensor, "
                    f"16-bit, {plant.params['noise_rms'] * 1e3:g} nm noise), seed {seed}", f"log: {LOG_FILES.get(name, name)}"]
        if name in REMANENT_NAMES:
            comments.append(f"remanent start: an earlier excursion to Uy {REMANENT_LEVELS[0]:g} V, Uz "
                            f"{REMANENT_LEVELS[1]:g} V and back, {REMANENT_REST_S:g} s before the log (not in it)")
        if steps is not None:
            comments.append("step_times: " + " ".join(f"{s:.6g}" for s in steps))
        if any(saturated[name]):
            comments.append(f"saturated samples (ADC range +-{plant.params['adc_range']:g} um): "
                            f"y {saturated[name][0]}, z {saturated[name][1]}")
        path = os.path.join(out_dir, f"{LOG_FILES.get(name, name)}.csv")
        write_csv_atomic(path, header, [np.column_stack(cols)], digits=digits, comments=comments)
        paths[name] = path
    write_lab_logs.last_saturated = saturated
    return paths


def _step_times(U, Ts, t):
    jumps = np.flatnonzero(np.any(np.abs(np.diff(U, axis=0)) > 0.1, axis=1)) + 1
    return [float(t[k]) for k in jumps]


#: figure titles of the validation logs, in words
_TITLES = {"null_force": "null force under voltage steps", "pushes": "pushes at zero voltage",
           "combined": "pushes during voltage sines"}
_TITLES.update({f"{k}_remanent": f"{v}, remanent start" for k, v in list(_TITLES.items())})


def end_to_end(out_dir, echo: Callable[[str], None] = print, seed: int = 0, plant: LabPlant | None = None,
               design_options: dict | None = None, initial_state="estimate", **signal_options) -> list:
    """Calibrate on the lab logs, design the default observer, estimate the validation logs.

    Writes the logs into ``out_dir/lab_logs``, the model (``identified_model.json``) and the PNGs into
    ``out_dir``; prints the identification report and a table of the estimation errors; returns the
    list of PNG files. The figures are in ``end_to_end.last_result`` too. ``initial_state``: how each
    validation estimate starts (:meth:`piezo_uio.runtime.plant.Estimator.start`: "estimate", the
    default, finds the remanent state from the log's first samples at rest; "demagnetised"); the logs
    with a remanent start are also estimated from the demagnetised state, for comparison.
    """
    from piezo_uio import plots
    from piezo_uio.identification.identify import identify_model
    from piezo_uio.identification.report import format_identification_report
    from piezo_uio.logs import read_log
    from piezo_uio.observer.design import design_observer
    from piezo_uio.runtime.plant import Estimator
    from piezo_uio.sim.scenarios import metrics

    plant = LabPlant() if plant is None else plant
    os.makedirs(out_dir, exist_ok=True)
    logs = write_lab_logs(os.path.join(out_dir, "lab_logs"), seed=seed, plant=plant, **signal_options)
    saturated = dict(write_lab_logs.last_saturated)
    model, report = identify_model(*(logs[k] for k in LOG_NAMES), report_dir=out_dir)
    model.save(os.path.join(out_dir, "identified_model.json"))
    echo("end-to-end on the lab-like plant (Preisach-type hysteresis, creep, perturbed dynamics, 1.5 kHz sensor, "
         "16-bit, 5 nm noise; the README's lab table is measured on a perturbed variant of it, so its figures "
         "differ from these):")
    echo(format_identification_report(report))
    S_true = plant.compliance
    S_id = np.asarray(model.compliance)
    sp_err = 100 * (S_id - S_true) / S_true
    echo("compliance error against the lab plant [%]: " + ", ".join(
        f"s_{o}{i} {sp_err[a, b]:+.2f}" for a, o in enumerate("yz") for b, i in enumerate("yz")))
    clipped = {k: v for k, v in saturated.items() if any(v)}
    if clipped:
        echo(f"WARNING: displacement samples clipped at the ADC range (+-{plant.params['adc_range']:g} um): "
             + ", ".join(f"{k} y {v[0]} / z {v[1]}" for k, v in clipped.items())
             + " (no estimator can invert a clipped reading; expect errors after those samples)")
    obs = design_observer(model, **(design_options or {}))
    files = list(report["figures"])
    table, starts = {}, {}
    for name in VALIDATION_NAMES:
        ch = read_log(logs[name])
        steps = _step_times(ch.U, model.sample_time, ch.t)
        if not name.startswith("null_force"):
            steps = []
        runs = [(name, initial_state)] + ([(f"{name} (from 0)", "demagnetised")]
                                          if name in REMANENT_NAMES and initial_state != "demagnetised" else [])
        for label, start in runs:
            estimator = Estimator(obs, model)
            found = estimator.start(ch.U, ch.delta, start)
            est = estimator.run(ch.U, ch.delta)
            table[label] = metrics(ch.t, ch.F, est.F_hat, steps)
            starts[label] = found.summary() if found is not None else None
            if label == name:
                files.append(plots.save_force_estimates(os.path.join(out_dir, f"lab_{name}.png"), ch.t, ch.F,
                                                        {"identified model + UIO": est.F_hat},
                                                        title=f"Lab-like plant: {_TITLES.get(name, name)}",
                                                        marks=steps or None, U=ch.U))
    echo("estimation on the validation logs (mN, y / z):")
    echo("  log          max               max excl. 30 ms after steps   RMS            target (recommended profiles)")
    targets = {"null_force": "max excl. <= 0.15", "pushes": "RMS <= 0.05 (tracking)",
               "combined": "RMS <= 0.4 (sines + pushes)", "null_force_remanent": "max excl. <= 0.3",
               "pushes_remanent": "RMS <= 0.05 (tracking)", "combined_remanent": "RMS <= 0.3 (sines + pushes)"}
    for name, m in table.items():
        if name == REMANENT_NAMES[0]:
            echo(f"  after an earlier excursion the logs do not contain (Uy {REMANENT_LEVELS[0]:g} V, Uz "
                 f"{REMANENT_LEVELS[1]:g} V); '(from 0)': the observer started demagnetised:")
        echo(f"  {name:11s}  {m['max'][0]:6.3f} / {m['max'][1]:6.3f}   {m['max_excluding'][0]:6.3f} / "
             f"{m['max_excluding'][1]:6.3f}               {m['rms'][0]:6.3f} / {m['rms'][1]:6.3f}   "
             f"{targets.get(name, '')}")
    echo(f"  direct compliance error {sp_err[0, 0]:+.2f} / {sp_err[1, 1]:+.2f} %   (tests check: within 2 %); Gamma classes "
         "chosen: " + ", ".join(f"{k} {v}" for k, v in model.hysteresis_kinds().items()))
    for name in REMANENT_NAMES:
        st = starts.get(name)
        if st is not None:
            echo(f"  initial state of {name} ({st['assumption']}): remanent "
                 + " / ".join(f"{x:+.3f}" for x in st["remanent_um"]) + " um (measured "
                 + " / ".join(f"{x:+.3f}" for x in st["measured_at_rest_um"]) + " um), excursion "
                 + " / ".join(f"{x:+.2f}" for x in st["excursion_V"]) + " V")
    for name, st in starts.items():
        if st is not None and st["warning"]:
            echo(f"WARNING: {name}: {st['warning']}")
    end_to_end.last_result = {"model": model, "report": report, "observer": obs, "metrics": table,
                              "initial_states": starts,
                              "compliance_error_pct": sp_err.tolist(), "logs": logs,
                              "saturated_samples": saturated}
    return files
