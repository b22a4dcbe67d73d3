"""The figures of a design report: stability, steady-state gain, force bandwidth, noise gain, the pole
and zero tables (:func:`design_report`; :mod:`piezo_uio.observer.report` formats them as text)."""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from piezo_uio.observer.file import Observer
from piezo_uio.observer.structure import z_to_s

__all__ = ["steady_state_gain", "force_response", "force_bandwidth", "noise_gain", "pole_rows", "design_report"]


def _plant_tf(plant, z):
    """Gp_F(z), Gp_g(z) of the discrete plant."""
    X = np.linalg.solve(z * np.eye(plant.n) - plant.Ad, np.hstack([plant.BF, plant.Bw]))
    G = plant.C @ X
    return G[:, :2], G[:, 2:]


def _obs_tf(Ao, Bo, Co, Do, z, rows=slice(0, 2)):
    return Co[rows] @ np.linalg.solve(z * np.eye(Ao.shape[0]) - Ao, Bo) + Do[rows]


def steady_state_gain(obs_or_mats, plant):
    """(F -> Fhat, g -> Fhat) of plant + observer at z = 1 (should be I and 0)."""
    Ao, Bo, Co, Do = _mats(obs_or_mats)
    GF, Gg = _plant_tf(plant, 1.0)
    Go = _obs_tf(Ao, Bo, Co, Do, 1.0)
    return Go[:, :2] @ GF, Go[:, :2] @ Gg + Go[:, 2:]


def force_response(obs_or_mats, plant, freqs_hz):
    """F -> Fhat (len(f), 2, 2) of plant + observer on the unit circle at ``freqs_hz``."""
    Ao, Bo, Co, Do = _mats(obs_or_mats)
    z = np.exp(2j * math.pi * np.atleast_1d(np.asarray(freqs_hz, dtype=float)) * plant.Ts)
    # stacked solves, one (n x n) system per frequency
    GF = plant.C @ np.linalg.solve(z[:, None, None] * np.eye(plant.n) - plant.Ad, plant.BF)
    Xo = np.linalg.solve(z[:, None, None] * np.eye(Ao.shape[0]) - Ao, Bo[:, :2])
    Go = Co[:2] @ Xo + Do[:2, :2]
    return Go @ GF


def _mats(o):
    """(Ao, Bo, Co, Do) of an Observer or of a tuple that starts with them."""
    if isinstance(o, Observer):
        return o.Ao, o.Bo, o.Co, o.Do
    return o[:4]


def force_bandwidth(mats, plant):
    """Per-axis -3 dB frequency [Hz] of |F_i -> Fhat_i| (first crossing below 1/sqrt(2))."""
    nyq = 0.5 / plant.Ts
    fs = np.logspace(-1, math.log10(nyq), 600)
    T = force_response(mats, plant, fs)
    target = 1.0 / math.sqrt(2.0)
    bw = []
    for i in range(2):
        mag = np.abs(T[:, i, i])
        idx = np.nonzero(mag < target)[0]
        if idx.size == 0:
            bw.append(nyq)
            continue
        j = int(idx[0])
        if j == 0:
            bw.append(float(fs[0]))
            continue
        lo, hi = fs[j - 1], fs[j]
        for _ in range(60):
            mid = math.sqrt(lo * hi)
            if abs(force_response(mats, plant, [mid])[0, i, i]) < target:
                hi = mid
            else:
                lo = mid
        bw.append(math.sqrt(lo * hi))
    return bw


def noise_gain(Ao, Bo, Co, Do):
    """RMS of (Fhat, delta_hat) per unit RMS white noise on both displacement channels [mN/um]."""
    Bn = Bo[:, :2]
    X = scipy.linalg.solve_discrete_lyapunov(Ao, Bn @ Bn.T)
    Cn = Co[:4]
    Dn = Do[:4, :2]
    var = np.diag(Cn @ X @ Cn.T + Dn @ Dn.T)
    return np.sqrt(np.maximum(var, 0.0))


def pole_rows(z, Ts):
    rows = []
    for q in sorted(np.atleast_1d(z), key=lambda v: (-abs(v), -v.imag)):
        s = z_to_s(q, Ts)
        row = {"z": [float(q.real), float(q.imag)], "abs_z": float(abs(q))}
        if s is None:
            row.update({"s": None, "freq_hz": None, "damping": None, "time_constant_s": 0.0})
        else:
            wn = abs(s)
            row.update({
                "s": [float(s.real), float(s.imag)],
                "freq_hz": float(wn / (2 * math.pi)),
                "damping": float(-s.real / wn) if wn > 0 else 1.0,
                "time_constant_s": float(-1.0 / s.real) if s.real < 0 else None,  # None: no decay
            })
        rows.append(row)
    return rows


def design_report(obs_mats, plant, zeros, cbf_cond, noise_rms, extra=None) -> dict:
    """The design report (JSON-able dict); :func:`piezo_uio.observer.report.format_design_report` gives its text."""
    Ao, Bo, Co, Do = obs_mats
    Ts = plant.Ts
    eig = np.linalg.eigvals(Ao)
    rho = float(np.max(np.abs(eig)))
    stable = rho < 1.0
    rep = {
        "sample_time": Ts,
        "stable": bool(stable),
        "spectral_radius": rho,
        "stability_margin": 1.0 - rho,
        "observer_poles": pole_rows(eig, Ts),
        "invariant_zeros": pole_rows(zeros, Ts),
        "cbf_condition_number": cbf_cond,
    }
    if stable:
        ssF, ssg = steady_state_gain((Ao, Bo, Co, Do), plant)
        ng = noise_gain(Ao, Bo, Co, Do)
        rep.update({
            "steady_state_gain": ssF.tolist(),
            "steady_state_gain_error": float(np.max(np.abs(ssF - np.eye(2)))),
            "steady_state_g_to_force": float(np.max(np.abs(ssg))),
            "force_bandwidth_hz": force_bandwidth((Ao, Bo, Co, Do), plant),
            "force_noise_gain_mN_per_nm": (ng[:2] / 1000.0).tolist(),
            "displacement_noise_gain": ng[2:4].tolist(),
            "noise_rms_um": noise_rms,
            "expected_force_noise_rms_mN": (ng[:2] * noise_rms).tolist(),
        })
    else:
        rep.update({
            "steady_state_gain": None,
            "force_bandwidth_hz": None,
            "force_noise_gain_mN_per_nm": None,
            "noise_rms_um": noise_rms,
            "expected_force_noise_rms_mN": None,
        })
    if extra:
        rep.update(extra)
    return rep
