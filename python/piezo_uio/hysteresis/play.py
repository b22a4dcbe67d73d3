"""The play operator (Eq. 6), the classical Prandtl-Ishlinskii operator (Eq. 7) and the asymmetric PI
(docs/hysteresis.md, "pi" and "api").

The play outputs are computed by a parallel prefix scan: s[k] = clip(s[k-1], u[k] - r, u[k] + r) is the
composition of clip maps, and clip(clip(x, l1, h1), l2, h2) = clip(x, clip(l1, l2, h2), clip(h1, l2, h2))
holds exactly in floating point (min / max only select), so log2(N) doubling steps give bit-for-bit the
sequential recursion. :func:`play_outputs` runs that recursion in the compiled core (the same numbers,
~100x faster on a long log); :func:`play_outputs_scan` is the numpy scan.
"""

from __future__ import annotations

import numpy as np

from piezo_uio.errors import ModelError
from piezo_uio.hysteresis.base import OperatorBase, as_input, held_input
from piezo_uio.model.hysteresis_params import PIParams, check_params

__all__ = ["play_outputs", "play_outputs_scan", "play_columns", "poly_columns", "play_forget_sample", "PIOperator",
           "APIOperator"]

_SCAN_BLOCK = 32  #: samples per block of the play scan (log2 of it doubling steps, then one clip per block)


def _checked(u, thresholds, initial):
    u = as_input(u)
    r = np.asarray(thresholds, dtype=np.float64).reshape(-1)
    s0 = np.zeros(r.size) if initial is None else np.asarray(initial, dtype=np.float64).reshape(-1)
    if s0.shape != r.shape:
        raise ModelError(f"play_outputs: initial has {s0.size} states for {r.size} thresholds")
    return u, r, s0


def play_outputs(u, thresholds, initial=None) -> np.ndarray:
    """Play outputs s (N, n) of Eq. 6 for u (N,) and thresholds (n,), from s[-1] = ``initial`` (n,)
    (default 0). A non-finite u[k] holds every play. The sequential recursion in the compiled core
    (bit for bit :func:`play_outputs_scan`)."""
    from piezo_uio import _core

    u, r, s0 = _checked(u, thresholds, initial)
    return _core.play_outputs(u, r, s0)


def play_columns(u, thresholds, filt=None, rows=None, initial=None) -> np.ndarray:
    """The play outputs of :func:`play_outputs` (from ``initial``, default 0) each passed through the linear
    filter ``filt = (b, a)`` from rest (scipy.signal.lfilter's numbers to rounding; None: no filter),
    taken at the increasing sample indices ``rows`` (default: every sample): (len(rows), n). One pass in
    the compiled core that steps only the plays the input moves (bindings/fit_kernels.cpp)."""
    from piezo_uio import _core

    u, r, s0 = _checked(u, thresholds, initial)
    b, a = _filter(filt)
    rows = np.arange(u.size) if rows is None else np.asarray(rows, dtype=np.int64)
    return _core.pi_columns(u, r, s0, b, a, rows)


def _filter(filt):
    if filt is None:
        return np.ones(1), np.ones(1)
    return tuple(np.atleast_1d(np.asarray(x, dtype=np.float64)) for x in filt)


def poly_columns(u, powers, filt=None, rows=None) -> np.ndarray:
    """The asymmetric PI's polynomial terms u^p (p in ``powers``) each through ``filt = (b, a)`` from rest
    (lfilter's numbers to rounding; None: no filter), at the increasing ``rows`` (default: every
    sample): (len(rows), len(powers)), in the compiled core."""
    from piezo_uio import _core

    u = as_input(u)
    b, a = _filter(filt)
    rows = np.arange(u.size) if rows is None else np.asarray(rows, dtype=np.int64)
    return _core.poly_columns(u, np.asarray(powers, dtype=np.int32), b, a, rows)


def play_forget_sample(u, thresholds) -> int:
    """The first sample of u from which every play of ``thresholds`` no longer depends on its initial
    state (the plays from -1e300 and from +1e300 agree there, and so from then on), or len(u)."""
    from piezo_uio import _core

    u, r, _ = _checked(u, thresholds, None)
    return int(_core.play_forget_sample(u, r))


def play_outputs_scan(u, thresholds, initial=None) -> np.ndarray:
    """:func:`play_outputs` by the parallel prefix scan of clip maps in numpy (see the module doc)."""
    u, r, s0 = _checked(u, thresholds, initial)
    n, m = u.size, r.size
    if n == 0:
        return np.zeros((0, m))
    B = _SCAN_BLOCK
    nb = -(-n // B)
    uu = np.full(nb * B, np.nan)
    uu[:n] = u
    fin = np.isfinite(uu)[:, None]
    lo = np.where(fin, uu[:, None] - r[None, :], -np.inf).reshape(nb, B, m)
    hi = np.where(fin, uu[:, None] + r[None, :], np.inf).reshape(nb, B, m)
    # Hillis-Steele inclusive scan inside each block of B samples: map[k] <- map[k] o map[k - d]
    d = 1
    while d < B:
        lc, hc = lo[:, d:], hi[:, d:]
        new_lo = np.minimum(np.maximum(lo[:, :-d], lc), hc)
        new_hi = np.minimum(np.maximum(hi[:, :-d], lc), hc)
        lo[:, d:] = new_lo
        hi[:, d:] = new_hi
        d *= 2
    # the state entering each block, block by block (exact: one clip per block)
    start = np.empty((nb, m))
    s = s0.copy()
    lo_end, hi_end = lo[:, -1], hi[:, -1]
    for b in range(nb):
        start[b] = s
        s = np.minimum(np.maximum(s, lo_end[b]), hi_end[b])
    out = np.minimum(np.maximum(start[:, None, :], lo), hi).reshape(nb * B, m)
    return out[:n]


class PIOperator(OperatorBase):
    """g[k] = sum_i w_i s_i[k] (Eq. 6-7), plays from 0."""

    kind = "pi"

    def __init__(self, params: PIParams):
        check_params(params, "<operator>", self.kind)
        self.params = params
        self.reset()

    def reset(self) -> None:
        self.state = np.zeros(len(self.params.thresholds))

    def _h(self, u):
        # (the weighted sum of the plays in the compiled core: no (N, n) array of every play output)
        from piezo_uio import _core

        g, self.state = _core.play_sum(u, np.asarray(self.params.thresholds, dtype=np.float64),
                                       np.asarray(self.params.weights, dtype=np.float64), self.state)
        return g

    def run(self, u) -> np.ndarray:
        """g (N,) for u (N,); state carries over."""
        return self._h(as_input(u))


class APIOperator(PIOperator):
    """g[k] = sum_i w_i s_i[k] + sum_p a_p u[k]^p (a non-finite u holds the polynomial's last value);
    ``params`` an APIParams."""

    kind = "api"

    def reset(self) -> None:
        super().reset()
        self.last_u = 0.0

    def _h(self, u):
        g = super()._h(u)
        # the last finite u (the initial 0 before the first): poly(0) = 0 is the rest value
        uf = held_input(u, self.last_u)
        if uf.size:
            self.last_u = float(uf[-1])
        for p, a in enumerate(self.params.poly, start=2):
            g = g + a * uf ** p
        return g
