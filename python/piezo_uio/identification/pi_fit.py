"""A classical Prandtl-Ishlinskii operator fitted to one input / output pair (public
``piezo_uio.fit_prandtl_ishlinskii``).

y ~ offset + sum_k w_k play(u; r_k): n hysterons, thresholds r_k = A k / n (k = 0..n-1, A the largest
|u|), weights of one sign by bounded linear least squares (scipy.optimize.lsq_linear; both signs tried,
the better kept: the cross transfers have a negative static gain, written as a PI negative as a whole,
see :mod:`piezo_uio.model.model`), and a displacement offset fitted and reported, not folded into the
operator. An optional linear filter on the play columns (e.g. the dynamics D with unit DC gain) fits
y = D[Gamma(u)] + offset, still linear in the weights.

``identify`` itself chooses among every hysteresis class (:mod:`piezo_uio.identification.hysteresis_fit`);
this is the single-class fit for scripts and notebooks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import scipy.optimize

from piezo_uio import _core
from piezo_uio.errors import PiezoUIOError
from piezo_uio.hysteresis.play import play_outputs
from piezo_uio.identification.hysteresis_fit import DEFAULT_PI_SIZE, pi_thresholds
from piezo_uio.model.hysteresis_params import PIParams

__all__ = ["PIFit", "default_thresholds", "fit_prandtl_ishlinskii"]


def default_thresholds(u, n_hysterons: int = DEFAULT_PI_SIZE) -> np.ndarray:
    """r_k = A k / n, k = 0..n-1, A = max |u| (r_0 = 0 is the linear term; every play is exercised)."""
    a = float(np.max(np.abs(u)))
    if not (a > 0 and math.isfinite(a)):
        raise PiezoUIOError("fit_prandtl_ishlinskii: the input is zero (nothing to fit)")
    n = int(n_hysterons)
    if n < 1:
        raise PiezoUIOError(f"n_hysterons must be >= 1, got {n_hysterons!r}")
    return pi_thresholds(a, n)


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
        return _core.PrandtlIshlinskii(np.asarray(self.thresholds, float), np.asarray(self.weights, float))

    @property
    def params(self) -> PIParams:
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


def fit_prandtl_ishlinskii(u, y, n_hysterons: int = DEFAULT_PI_SIZE, thresholds=None, sign="auto",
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
    P = play_outputs(u, r)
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

