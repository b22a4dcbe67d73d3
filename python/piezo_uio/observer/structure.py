"""Structure checks of a design: C BF conditioning, invariant zeros (strong detectability) and the
detectability of a Kalman filter's augmented pair.

With the force entering through BF and relative degree one, C BF (2x2) must be invertible; the
inverse-dynamics methods ("uio", "inverse") then have n - 2 error poles fixed at the invariant zeros of
the sampled force path (Ad, BF, C), which must lie inside the unit circle (strong detectability). A
Kalman filter needs less: every mode of its augmented pair on or outside the unit circle seen by the
displacements (PBH test).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from piezo_uio.errors import DesignError
from piezo_uio.model.realization import force_input_matrix, realize

__all__ = [
    "CBF_COND_MAX",
    "ZERO_MARGIN",
    "spectral_radius",
    "check_cbf",
    "invariant_zeros",
    "invariant_zeros_pencil",
    "continuous_invariant_zeros",
    "continuous_zero_check",
    "outside_zeros",
    "check_zeros",
    "check_detectable",
    "describe_z",
    "z_to_s",
]

#: C BF is refused as rank deficient above this condition number (beyond it M = (C BF)^-1 carries
#: fewer than ~8 significant digits in double precision).
CBF_COND_MAX = 1e8
#: Strong detectability: every invariant zero must satisfy |z| < 1 - ZERO_MARGIN.
ZERO_MARGIN = 1e-9


def spectral_radius(A) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def check_cbf(plant):
    CBF = plant.C @ plant.BF
    s = np.linalg.svd(CBF, compute_uv=False)
    cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
    if not np.all(np.isfinite(CBF)) or s[0] == 0 or cond > CBF_COND_MAX:
        raise DesignError(
            f"C BF (force -> next displacement, {CBF.tolist()} um/mN) is rank deficient (condition "
            f"number {cond:.3g} > {CBF_COND_MAX:.0e}): the force cannot be reconstructed from one step "
            "of the dynamics (each force must act on its displacement with relative degree one; "
            "check the compliance s_p and the numerator degrees of D_ij)"
        )
    return np.linalg.inv(CBF), cond


def invariant_zeros(Ad, BF, C) -> np.ndarray:
    """Invariant zeros of the square system (Ad, BF, C) with C BF invertible (n - 2 of them).

    A zero z with zero direction (x, u): (Ad - z I) x + BF u = 0, C x = 0. Then u = -M C Ad x and
    P Ad x = z x with x in null(C), P = I - BF M C; since C P = 0, P Ad maps null(C) into itself and
    the zeros are the eigenvalues of N^T P Ad N, N an orthonormal basis of null(C).
    """
    M = np.linalg.inv(C @ BF)
    P = np.eye(Ad.shape[0]) - BF @ M @ C
    N = scipy.linalg.null_space(C)
    return np.linalg.eigvals(N.T @ P @ Ad @ N)


def invariant_zeros_pencil(A, B, C, D=None, continuous=False) -> np.ndarray:
    """Finite generalised eigenvalues of the Rosenbrock pencil [[A - z I, B], [C, D]] (cross-check)."""
    n, m = B.shape
    p = C.shape[0]
    D = np.zeros((p, m)) if D is None else D
    Mp = np.block([[A, B], [C, D]])
    Np = np.zeros_like(Mp)
    Np[:n, :n] = np.eye(n)
    w = scipy.linalg.eigvals(Mp, Np, homogeneous_eigvals=True)
    alpha, beta = w[0], w[1]
    scale = max(np.linalg.norm(Mp, 2), 1.0)
    finite = np.abs(beta) > 1e-10 * np.abs(alpha) + 1e-300
    z = alpha[finite] / beta[finite]
    return z[np.abs(z) < 1e8 * scale]


def continuous_invariant_zeros(model) -> np.ndarray:
    """Invariant zeros of the continuous (A, B E, C) (s-plane), by the same null(C) reduction."""
    r = realize(model)
    BF = r.B @ force_input_matrix(model)
    M = np.linalg.inv(r.C @ BF)
    P = np.eye(r.n) - BF @ M @ r.C
    N = scipy.linalg.null_space(r.C)
    return np.linalg.eigvals(N.T @ P @ r.A @ N)


def continuous_zero_check(model, zeros, Ts, slow=0.3):
    """Compare the discrete zeros with exp(s Ts) of the continuous ones where |s Ts| < ``slow``.

    ZOH maps poles exactly but zeros only approximately (the error grows with |s Ts|; fast zeros,
    |s Ts| > 1, have no close discrete counterpart). Returns the largest distance for the slow ones.
    """
    try:
        sz = continuous_invariant_zeros(model)
    except np.linalg.LinAlgError:
        return None
    dist = [float(np.min(np.abs(zeros - np.exp(s * Ts)))) for s in sz if abs(s * Ts) < slow]
    return {"continuous_zeros_s": [[float(s.real), float(s.imag)] for s in sz],
            "slow_limit_sTs": slow, "max_distance_slow": max(dist) if dist else 0.0}


def outside_zeros(zeros):
    """The invariant zeros on or outside the circle |z| = 1 - ZERO_MARGIN (largest first)."""
    return sorted((z for z in zeros if abs(z) >= 1.0 - ZERO_MARGIN), key=lambda q: -abs(q))


def check_zeros(zeros, Ts, method="uio", alternatives=""):
    """Strong detectability, required by the inverse-dynamics methods ("uio", "inverse") only.

    ``alternatives``: the sentence naming what works instead (:func:`piezo_uio.observer.advice.what_works`)."""
    bad = outside_zeros(zeros)
    if bad:
        desc = ", ".join(describe_z(z, Ts) for z in bad)
        raise DesignError(
            f"not strongly detectable: invariant zero(s) of (Ad, BF, C) on or outside the unit circle: "
            f"{desc}. The inverse dynamics would be unstable (a non-minimum-phase sampled force path): "
            f"the inverse-dynamics methods (uio, inverse; asked: {method}) cannot be used on this model"
            + (f"; {alternatives}" if alternatives else "")
        )


def check_detectable(Aa, Ca, what="Kalman filter"):
    """PBH test: every eigenvalue of Aa on or outside the unit circle is observable through Ca
    (rank [lambda I - Aa; Ca] = na). That, not strong detectability, is what a Kalman filter needs."""
    na = Aa.shape[0]
    lam = np.linalg.eigvals(Aa)
    scale = max(1.0, float(np.linalg.norm(Aa, 2)))
    bad = []
    for q in lam:
        if abs(q) < 1.0 - 1e-9:
            continue
        Mpbh = np.vstack([q * np.eye(na) - Aa, Ca.astype(complex)])
        sv = np.linalg.svd(Mpbh, compute_uv=False)
        if sv[-1] <= 1e-9 * scale:
            bad.append(q)
    if bad:
        desc = ", ".join(f"z = {q.real:.6g}{q.imag:+.6g}j" for q in bad[:4])
        raise DesignError(
            f"{what}: the augmented pair (Aa, Ca) (state, force model) is not detectable: mode(s) {desc} on or "
            "outside the unit circle are not seen by the displacements (an invariant zero of the force path "
            "at z = 1, or a compliance that hides a force): no steady-state Kalman filter exists"
        )


def describe_z(z, Ts):
    s = z_to_s(z, Ts)
    txt = f"z = {z.real:.6g}{z.imag:+.6g}j (|z| = {abs(z):.6g}"
    if s is not None:
        txt += f", s = {s.real:.6g}{s.imag:+.6g}j rad/s"
    return txt + ")"


def z_to_s(z, Ts):
    z = complex(z)
    if abs(z) < 1e-300:
        return None
    return complex(np.log(z)) / Ts
