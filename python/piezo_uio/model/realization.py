"""Well-conditioned state-space realisation of the 2x2 dynamics D(s) and its exact ZOH discretisation.

Conventions (docs/ARCHITECTURE.md):

* one block per transfer, in ``TRANSFERS`` order ("yy", "yz", "zy", "zz"); block ``t`` is driven by
  column ``t`` of ``B`` only and feeds row 0 (yy, yz) or row 1 (zy, zz) of ``C``;
* every block realises ``D_ij`` normalised to unit DC gain, in real modal (real Jordan) form: one
  2x2 rotation block ``[[sigma, omega], [-omega, sigma]]`` per complex pole pair, one scalar per real
  pole, the input and output weights of each mode balanced (equal norm). This is the well-scaled
  coordinate system every numerical step (rank, observability, Riccati, Lyapunov) works in; the
  controllable canonical form of Eq. 5 (coefficients up to 1e11) is never formed.
  A transfer with repeated (or nearly repeated) poles, where the modal form would be ill-conditioned,
  is realised instead as a balanced realisation of the frequency-scaled transfer.
* plant input ``v = g + E F`` with ``E = [[-s_yy, 0], [0, -s_yz], [-s_zy, 0], [0, -s_zz]]``;
  continuous ``x' = A x + B v``, ``delta = C x``; discrete (exact zero-order hold at the model's
  sample time) ``x[k+1] = Ad x[k] + Bd v[k]``, ``Bw = Bd``, ``BF = Bd E``.

The functions take any object with the attributes of ``piezo_uio.model.model.Model`` (``sample_time``,
``dynamics[key].num / .den``, ``compliance``), so they can be used on a model under construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from piezo_uio.errors import ModelError
from piezo_uio.model.conventions import TRANSFERS, output_index
from piezo_uio.model.conventions import force_input_matrix as _force_input_matrix

__all__ = [
    "TRANSFERS",
    "ContinuousRealization",
    "DiscretePlant",
    "normalized_transfer",
    "realize_transfer",
    "realize",
    "force_input_matrix",
    "discretize",
    "discretize_transfer",
    "frequency_response",
]

#: Relative pole separation below which the modal form is considered ill-conditioned.
_REPEATED_POLE_TOL = 1e-6


@dataclass(frozen=True)
class ContinuousRealization:
    """``x' = A x + B v``, ``delta = C x``; ``blocks[t]`` is the slice of the states of transfer t."""

    A: np.ndarray  # (n, n)
    B: np.ndarray  # (n, 4)
    C: np.ndarray  # (2, n)
    blocks: tuple  # tuple of 4 slices, in TRANSFERS order

    @property
    def n(self) -> int:
        return self.A.shape[0]


@dataclass(frozen=True)
class DiscretePlant:
    """Exact ZOH plant ``x[k+1] = Ad x + Bw g + BF F``, ``delta = C x`` (``Bd = Bw``, ``BF = Bd E``)."""

    Ad: np.ndarray  # (n, n)
    Bd: np.ndarray  # (n, 4) input v = g + E F
    C: np.ndarray  # (2, n)
    E: np.ndarray  # (4, 2)
    Bw: np.ndarray  # (n, 4) = Bd
    BF: np.ndarray  # (n, 2) = Bd E
    Ts: float
    blocks: tuple

    @property
    def n(self) -> int:
        return self.Ad.shape[0]


def _transfer_arrays(model, key):
    try:
        tr = model.dynamics[key]
    except (KeyError, TypeError, AttributeError) as exc:
        raise ModelError(f"dynamics: missing transfer {key!r}") from exc
    num = np.atleast_1d(np.asarray(tr.num, dtype=float))
    den = np.atleast_1d(np.asarray(tr.den, dtype=float))
    return num, den


def normalized_transfer(num, den, key="?"):
    """(num, den) with leading zeros stripped, den monic and unit DC gain; checks strict properness."""
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    if num.size == 0 or den.size == 0 or not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
        raise ModelError(f"dynamics.{key}: num and den must be non-empty finite arrays")
    if num.size >= den.size:
        raise ModelError(
            f"dynamics.{key}: must be strictly proper (deg num {num.size - 1} < deg den {den.size - 1});"
            " the observers need relative degree one"
        )
    if den[-1] == 0.0 or num[-1] == 0.0:
        raise ModelError(f"dynamics.{key}: DC gain is zero or infinite, cannot normalise to 1")
    dc = num[-1] / den[-1]
    return num / (dc * den[0]), den / den[0]


def _modal_block(num, den):
    """Real modal realisation (A, b, c) of the monic-denominator transfer num/den, or None."""
    poles = np.roots(den)
    n = poles.size
    scale = max(np.max(np.abs(poles)), 1e-300)
    # distinct poles required: residue formula and modal form are well-conditioned only then
    diffs = np.abs(poles[:, None] - poles[None, :]) + np.eye(n) * scale
    if np.min(diffs) < _REPEATED_POLE_TOL * scale:
        return None
    dden = np.polyder(den)
    real = [p.real for p in poles if abs(p.imag) <= 1e-12 * scale]
    cplx = [p for p in poles if p.imag > 1e-12 * scale]
    if len(real) + 2 * len(cplx) != n:
        return None
    A = np.zeros((n, n))
    b = np.zeros(n)
    c = np.zeros(n)
    i = 0
    for p in sorted(cplx, key=lambda q: -q.imag):
        r = np.polyval(num, p) / np.polyval(dden, p)  # residue at p (conj at conj(p))
        sig, om = p.real, p.imag
        # mode z' = p z + u, y = 2 Re(r z); z = x1 + i x2
        A[i:i + 2, i:i + 2] = [[sig, -om], [om, sig]]
        bb = np.array([1.0, 0.0])
        cc = np.array([2.0 * r.real, -2.0 * r.imag])
        alpha = np.sqrt(np.linalg.norm(cc) / np.linalg.norm(bb))  # balance |b| = |c| (same on both)
        b[i:i + 2] = bb * alpha
        c[i:i + 2] = cc / alpha
        i += 2
    for p in sorted(real):
        r = np.polyval(num, p) / np.polyval(dden, p)
        A[i, i] = p
        alpha = np.sqrt(abs(r)) if r != 0 else 1.0
        b[i] = alpha
        c[i] = r / alpha
        i += 1
    return A, b, c


def _balanced_block(num, den):
    """Balanced realisation of num/den via a frequency-scaled controllable form (fallback)."""
    poles = np.roots(den)
    w0 = float(np.max(np.abs(poles))) or 1.0
    n = den.size - 1
    # scaled variable s = w0 p: den(w0 p) / w0^n is well scaled in p
    k = np.arange(den.size)[::-1]
    dens = den / w0 ** (n - k)  # coefficient of p^k is den_k w0^k / w0^n
    nums = np.concatenate([np.zeros(den.size - num.size), num])
    nums = nums / w0 ** (n - k)
    nums = nums[1:]
    As = np.zeros((n, n))
    As[0, :] = -dens[1:]
    As[1:, :-1] = np.eye(n - 1)
    bs = np.zeros(n)
    bs[0] = 1.0
    cs = nums.copy()
    Wc = scipy.linalg.solve_continuous_lyapunov(As, -np.outer(bs, bs))
    Wo = scipy.linalg.solve_continuous_lyapunov(As.T, -np.outer(cs, cs))
    Lc = scipy.linalg.cholesky((Wc + Wc.T) / 2, lower=True)
    Lo = scipy.linalg.cholesky((Wo + Wo.T) / 2, lower=True)
    U, s, Vt = np.linalg.svd(Lo.T @ Lc)
    Ti = Lc @ Vt.T / np.sqrt(s)  # x = Ti xb
    T = (U.T / np.sqrt(s)[:, None]) @ Lo.T  # xb = T x, T @ Ti = I
    Ab = T @ As @ Ti
    bb = T @ bs
    cb = cs @ Ti
    # p = s / w0: d/dt = w0 d/dp-time, so A = w0 Ab, and the input scaled to keep the transfer
    return w0 * Ab, np.sqrt(w0) * bb, np.sqrt(w0) * cb


def realize_transfer(num, den, key="?"):
    """Well-conditioned realisation (A, b, c) of one DC-normalised strictly proper transfer."""
    num, den = normalized_transfer(num, den, key)
    with np.errstate(all="ignore"):  # (extreme coefficients: the checks below say what is wrong)
        try:
            blk = _modal_block(num, den)
        except (np.linalg.LinAlgError, scipy.linalg.LinAlgError, ValueError, ArithmeticError):
            blk = None
        if blk is None:
            try:
                blk = _balanced_block(num, den)
            except (np.linalg.LinAlgError, scipy.linalg.LinAlgError, ValueError, ArithmeticError) as exc:
                raise ModelError(f"dynamics.{key}: no balanced realisation (unstable, non-minimal, or "
                                 "coefficients too far apart to compute with?)") from exc
    if not all(np.all(np.isfinite(np.asarray(b, dtype=float))) for b in blk):
        raise ModelError(f"dynamics.{key}: no finite realisation (coefficients too far apart to compute with)")
    return blk


def realize(model) -> ContinuousRealization:
    """Block-diagonal continuous realisation of the four DC-normalised D_ij (see module doc)."""
    blocks = [realize_transfer(*_transfer_arrays(model, key), key=key) for key in TRANSFERS]
    n = sum(b[0].shape[0] for b in blocks)
    A = np.zeros((n, n))
    B = np.zeros((n, 4))
    C = np.zeros((2, n))
    slices = []
    i = 0
    for t, (key, (Ab, bb, cb)) in enumerate(zip(TRANSFERS, blocks)):
        m = Ab.shape[0]
        sl = slice(i, i + m)
        A[sl, sl] = Ab
        B[sl, t] = bb
        C[output_index(key), sl] = cb
        slices.append(sl)
        i += m
    return ContinuousRealization(A=A, B=B, C=C, blocks=tuple(slices))


def force_input_matrix(model) -> np.ndarray:
    """``E`` (4 x 2) of ``model.compliance``: ``v_ij = Gamma_ij - s_ij F_j`` (see
    :func:`piezo_uio.model.conventions.force_input_matrix`)."""
    s = np.asarray(model.compliance, dtype=float)
    if s.shape != (2, 2) or not np.all(np.isfinite(s)):
        raise ModelError("compliance: must be a finite 2x2 array [um/mN]")
    return _force_input_matrix(s)


def _zoh(A, B, Ts):
    """Exact ZOH (Ad, Bd) via the matrix exponential of the augmented matrix (scaled-and-squared)."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A * Ts
    M[:n, n:] = B * Ts
    eM = scipy.linalg.expm(M)
    return eM[:n, :n], eM[:n, n:]


def discretize(model, realization: ContinuousRealization | None = None) -> DiscretePlant:
    """Exact zero-order-hold discretisation at ``model.sample_time`` (block by block)."""
    Ts = float(model.sample_time)
    if not (np.isfinite(Ts) and Ts > 0):
        raise ModelError("sample_time: must be a positive finite number [s]")
    r = realization if realization is not None else realize(model)
    Ad = np.zeros_like(r.A)
    Bd = np.zeros_like(r.B)
    with np.errstate(all="ignore"):
        for t, sl in enumerate(r.blocks):
            try:
                Ad[sl, sl], Bd[sl, t:t + 1] = _zoh(r.A[sl, sl], r.B[sl, t:t + 1], Ts)
            except (np.linalg.LinAlgError, scipy.linalg.LinAlgError, ValueError, ArithmeticError):
                Ad[sl, sl] = np.nan
    for t, sl in enumerate(r.blocks):
        if not (np.all(np.isfinite(Ad[sl, sl])) and np.all(np.isfinite(Bd[sl, t]))):
            key = TRANSFERS[t] if t < len(TRANSFERS) else str(t)
            raise ModelError(f"dynamics.{key}: not finite once discretised at sample_time {Ts:g} s (poles times "
                             "the sample time too large to compute with)")
    E = force_input_matrix(model)
    return DiscretePlant(Ad=Ad, Bd=Bd, C=r.C.copy(), E=E, Bw=Bd, BF=Bd @ E, Ts=Ts, blocks=r.blocks)


def discretize_transfer(num, den, Ts: float, key="?"):
    """Exact ZOH (Ad (n, n), bd (n, 1), c (1, n)) at ``Ts`` of one DC-normalised transfer, realised as
    its block in :func:`realize`."""
    A, b, c = realize_transfer(num, den, key)
    Ad, bd = _zoh(A, b.reshape(-1, 1), Ts)
    return Ad, bd, c.reshape(1, -1)


def frequency_response(A, B, C, D, s):
    """``C (s I - A)^-1 B + D`` at each complex point of ``s`` -> array (len(s), p, m)."""
    s = np.atleast_1d(s)
    n = A.shape[0]
    out = np.empty((s.size, C.shape[0], B.shape[1]), dtype=complex)
    eye = np.eye(n)
    for i, si in enumerate(s):
        out[i] = C @ np.linalg.solve(si * eye - A, B) + D
    return out
