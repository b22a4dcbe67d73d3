"""The compositions of the runtime form (Ao, Bo, Co, Do, Cp, Dp) of each method: the inverse-dynamics
observers ("uio", "inverse"; :func:`compose_inverse`) and the steady-state Kalman filter on the state
augmented with a force model (:func:`kalman_augmented`, :func:`kalman_gain`, :func:`compose_kalman`,
:func:`tune_kalman`). :mod:`piezo_uio.observer.design` has the derivations."""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from piezo_uio.errors import DesignError
from piezo_uio.model.conventions import RUNTIME_INPUTS
from piezo_uio.observer.figures import force_bandwidth
from piezo_uio.observer.structure import spectral_radius

__all__ = ["place_lambda", "compose_inverse", "kalman_augmented", "kalman_gain", "compose_kalman", "tune_kalman"]


def place_lambda(poles):
    """Real 2x2 matrix with the two requested z-plane eigenvalues (a real pair or a conjugate pair)."""
    p = [complex(q) for q in np.atleast_1d(poles)]
    if len(p) == 1:
        p = p * 2
    if len(p) != 2:
        raise DesignError(f"poles: give the 2 output-injection poles (z-plane), got {len(p)}")
    for q in p:
        if not abs(q) < 1.0:
            raise DesignError(f"poles: {q} is not inside the unit circle")
    if abs(p[0].imag) > 0 or abs(p[1].imag) > 0:
        if abs(p[0] - p[1].conjugate()) > 1e-12 * (1 + abs(p[0])):
            raise DesignError(f"poles: complex poles must be a conjugate pair, got {p}")
        a, b = p[0].real, abs(p[0].imag)
        return np.array([[a, b], [-b, a]])
    return np.diag([p[0].real, p[1].real])


def compose_inverse(plant, K, filt, feedback="raw"):
    """Runtime matrices of the inverse-dynamics observers ("uio", "inverse").

    State w = [a (n), b (2), xf (2 nf)] with, after step k-1,
    a[k] = Ad xhat[k-1] + Bw g[k-1] + K (delta[k-1] - C xhat[k-1]), b[k] = C Ad xhat[k-1] + C Bw g[k-1]
    and xf the filter states (axis-major). Step k, from u = [delta[k], g[k]]::

        Fraw = M (delta - b)              (= Fraw[k-1], Eq. 11)
        Fhat = Cf xf + Df Fraw            (Eq. 12)
        xhat = a + BF Fx                  (Fx = Fraw; feedback="filtered": Fx = Fhat, the paper's
                                           literal loop where the state observer uses the filtered force)
        a+ = (Ad - K C) xhat + K delta + Bw g,   b+ = C Ad xhat + C Bw g,   xf+ = Af xf + Bf Fraw

    Every signal is kept as a pair (map from w, map from u).
    """
    n = plant.n
    Ad, Bw, BF, C = plant.Ad, plant.Bw, plant.BF, plant.C
    M = np.linalg.inv(C @ BF)
    I2 = np.eye(2)
    Af, Bf, Cf, Df, Chold = (np.kron(I2, filt[k]) for k in ("Af", "Bf", "Cf", "Df", "Chold"))
    nf = Af.shape[0]
    nw = n + 2 + nf
    ia, ib, jf = slice(0, n), slice(n, n + 2), slice(n + 2, nw)

    def sel(rows, cols, width):
        m = np.zeros((rows, width))
        m[:, cols] = np.eye(rows)
        return m

    a = (sel(n, ia, nw), np.zeros((n, RUNTIME_INPUTS)))
    bb = (sel(2, ib, nw), np.zeros((2, RUNTIME_INPUTS)))
    xf = (sel(nf, jf, nw), np.zeros((nf, RUNTIME_INPUTS)))
    delta = (np.zeros((2, nw)), sel(2, slice(0, 2), RUNTIME_INPUTS))
    g = (np.zeros((4, nw)), sel(4, slice(2, 6), RUNTIME_INPUTS))
    fraw = (M @ (delta[0] - bb[0]), M @ (delta[1] - bb[1]))
    fhat = (Cf @ xf[0] + Df @ fraw[0], Cf @ xf[1] + Df @ fraw[1])
    fx = fraw if feedback == "raw" else fhat
    xhat = (a[0] + BF @ fx[0], a[1] + BF @ fx[1])
    AK = Ad - K @ C
    a_next = [AK @ xhat[i] + K @ delta[i] + Bw @ g[i] for i in range(2)]
    b_next = [C @ Ad @ xhat[i] + C @ Bw @ g[i] for i in range(2)]
    xf_next = [Af @ xf[i] + Bf @ fraw[i] for i in range(2)]
    Ao = np.vstack([a_next[0], b_next[0], xf_next[0]])
    Bo = np.vstack([a_next[1], b_next[1], xf_next[1]])
    Co = np.vstack([fhat[0], C @ xhat[0], xhat[0]])
    Do = np.vstack([fhat[1], C @ xhat[1], xhat[1]])
    # prediction of a missing delta[k]: the force held at the last filtered estimate,
    # delta_pred = b + C BF Fhat[k-1] (then Fraw[k-1] = Fhat[k-1])
    Cp = bb[0] + (C @ BF) @ Chold @ xf[0]
    Dp = np.zeros((2, 4))
    return Ao, Bo, Co, Do, Cp, Dp, M


def kalman_augmented(plant, force_model):
    n = plant.n
    Ts = plant.Ts
    if force_model == "random_walk":
        na = 2
        Aa = np.block([[plant.Ad, plant.BF], [np.zeros((2, n)), np.eye(2)]])
    elif force_model == "integrated_random_walk":
        na = 4
        Aa = np.block([
            [plant.Ad, plant.BF, np.zeros((n, 2))],
            [np.zeros((2, n)), np.eye(2), Ts * np.eye(2)],
            [np.zeros((2, n)), np.zeros((2, 2)), np.eye(2)],
        ])
    else:
        raise DesignError(f"force_model must be 'random_walk' or 'integrated_random_walk', got {force_model!r}")
    Ba = np.vstack([plant.Bw, np.zeros((na, 4))])
    Ca = np.hstack([plant.C, np.zeros((2, na))])
    return Aa, Ba, Ca


def kalman_gain(Aa, Ca, Q, R):
    try:
        Pp = scipy.linalg.solve_discrete_are(Aa.T, Ca.T, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"Kalman filter: the Riccati equation has no stabilising solution ({exc})") from exc
    S = Ca @ Pp @ Ca.T + R
    L = Pp @ Ca.T @ np.linalg.inv(S)
    return L, Pp


def compose_kalman(plant, Aa, Ba, Ca, L):
    """Predictor state w = xa[k|k-1]; update xa[k|k] = w + L (delta - Ca w); output from xa[k|k]."""
    n = plant.n
    na_tot = Aa.shape[0]
    Sd = np.hstack([np.eye(2), np.zeros((2, 4))])
    Sg = np.hstack([np.zeros((4, 2)), np.eye(4)])
    IL = np.eye(na_tot) - L @ Ca
    Ao = Aa @ IL
    Bo = Aa @ L @ Sd + Ba @ Sg
    U_w, U_u = IL, L @ Sd  # xa[k|k] = U_w w + U_u u
    Co = np.zeros((4 + n, na_tot))
    Do = np.zeros((4 + n, RUNTIME_INPUTS))
    Co[:2] = U_w[n:n + 2]
    Do[:2] = U_u[n:n + 2]
    Co[2:4] = plant.C @ U_w[:n]
    Do[2:4] = plant.C @ U_u[:n]
    Co[4:] = U_w[:n]
    Do[4:] = U_u[:n]
    Cp = Ca.copy()
    Dp = np.zeros((2, 4))
    return Ao, Bo, Co, Do, Cp, Dp


def kalman_filter(plant, augmented, q_state, q_force, R):
    """The steady-state Kalman filter of the augmented model ``augmented = (Aa, Ba, Ca)``
    (:func:`kalman_augmented`): process noise q_state [um^2] on each plant state and ``q_force``
    (q_Fy, q_Fz) on the last two augmented states (the force, or its rate), measurement noise R (2, 2).
    Returns (L, Q, runtime form)."""
    Aa, Ba, Ca = augmented
    n = plant.n
    Q = np.zeros_like(Aa)
    Q[:n, :n] = q_state * np.eye(n)
    Q[-2:, -2:] = np.diag(np.broadcast_to(q_force, (2,)))
    L, _ = kalman_gain(Aa, Ca, Q, R)
    return L, Q, compose_kalman(plant, Aa, Ba, Ca, L)


def tune_kalman(plant, augmented, q_state, R, bw_req):
    """Per-axis force process noise (q_Fy, q_Fz) of :func:`kalman_filter` such that each axis' -3 dB
    force bandwidth is ``bw_req`` Hz: a secant iteration on log(bandwidth) against log(q), axis by axis
    (the axes are nearly decoupled), stopped at 0.1 % relative bandwidth error.
    """
    nyq = 0.5 / plant.Ts
    if not (bw_req is not None and 0 < bw_req < 0.5 * nyq):
        raise DesignError(f"bandwidth must be in (0, {0.5 * nyq:g}) Hz for the Kalman filter, got {bw_req!r}")

    def bw_of(logq):
        _, _, mats = kalman_filter(plant, augmented, q_state, 10.0 ** logq, R)
        if spectral_radius(mats[0]) >= 1.0:
            raise DesignError("Kalman filter: unstable steady-state filter (numerical failure)")
        return np.log10(np.asarray(force_bandwidth(mats[:4], plant)))

    target = math.log10(bw_req)
    logq = np.array([-8.0, -8.0])
    slope = np.array([0.25, 0.25])  # d log(bw) / d log(q): 1/4 for a random walk seen through noise
    b = bw_of(logq)
    for _ in range(60):
        err = target - b
        if np.all(np.abs(err) < 4.3e-4):  # 0.1 % in bandwidth
            return 10.0 ** logq
        step = np.clip(err / slope, -3.0, 3.0)
        new_logq = logq + step
        if np.any(new_logq > 6) or np.any(new_logq < -30):
            break
        nb = bw_of(new_logq)
        moved = np.abs(step) > 1e-9
        est = np.where(moved, (nb - b) / np.where(moved, step, 1.0), slope)
        slope = np.where((est > 0.02) & (est < 2.0), est, slope)
        logq, b = new_logq, nb
    raise DesignError(f"Kalman filter: could not reach a force bandwidth of {bw_req:g} Hz "
                      f"(reached {10 ** b[0]:.4g}, {10 ** b[1]:.4g} Hz)")
