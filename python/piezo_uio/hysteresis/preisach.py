"""The discrete Preisach model (docs/hysteresis.md, "preisach"): relays on the triangle of cells.

A relay row is computed by a forward fill of its last switching event (u >= alpha sets 1, else
u <= beta sets 0, otherwise it holds), one relay row at a time (:func:`preisach_rows`).
"""

from __future__ import annotations

import numpy as np

from piezo_uio.hysteresis.base import OperatorBase, as_input
from piezo_uio.model.hysteresis_params import PreisachParams, check_params

__all__ = ["preisach_centres", "preisach_initial", "preisach_rows", "relay_outputs", "PreisachOperator"]


def preisach_centres(edges) -> np.ndarray:
    e = np.asarray(edges, dtype=np.float64)
    return 0.5 * (e[:-1] + e[1:])


def preisach_initial(edges) -> np.ndarray:
    """Demagnetised relay states R_ij[-1] (flat, rows i, j <= i): 1 where c_i + c_j < 0."""
    c = preisach_centres(edges)
    i, j = np.tril_indices(c.size)
    return (c[i] + c[j] < 0.0).astype(np.float64)


def preisach_rows(u, edges, initial_counts=None) -> np.ndarray:
    """Relay-row counts k (N, N_cells) (int): in row i the relays j < k_i are up (docs/hysteresis.md,
    the O(N) form), for u (N,), from ``initial_counts`` (default: demagnetised, k_i = #{j <= i :
    c_j < -c_i}). Vectorised per row: between two samples with u >= c_i (which set k_i = i + 1) k_i is
    the running minimum of #{j <= i : c_j < u} (a segmented cumulative minimum)."""
    u = as_input(u)
    c = preisach_centres(edges)
    N = c.size
    k0 = (_initial_counts(c) if initial_counts is None
          else np.asarray(initial_counts, dtype=np.int64).reshape(-1))
    fin = np.isfinite(u)
    cnt = np.searchsorted(c, np.where(fin, u, 0.0), side="left")  # #{j : c_j < u}
    out = np.empty((u.size, N), dtype=np.int64)
    big = N + 2
    for i in range(N):
        full = fin & (u >= c[i])
        m = np.where(fin, np.minimum(cnt, i + 1), i + 1)
        m[full] = i + 1
        seg = np.cumsum(full)  # segment 0 starts from the initial count, segment s at the s-th reset
        v = np.r_[k0[i], m] - np.r_[0, seg] * big
        out[:, i] = (np.minimum.accumulate(v) + np.r_[0, seg] * big)[1:]
    return out


def _initial_counts(c) -> np.ndarray:
    i, j = np.tril_indices(c.size)
    up = (c[i] + c[j] < 0.0)
    return np.bincount(i, weights=up, minlength=c.size).astype(np.int64)


def relay_outputs(u, edges, initial=None) -> np.ndarray:
    """Relay states R (N, N (N + 1) / 2) (float 0/1) of the Preisach triangle for u (N,), in the flat
    order of ``weights`` (i = 0..N-1, j = 0..i), from the relay states ``initial`` (default:
    demagnetised): the regressors of a Preisach fit."""
    c = preisach_centres(edges)
    ii, jj = np.tril_indices(c.size)
    k0 = None
    if initial is not None:
        R = np.asarray(initial, dtype=np.float64).reshape(-1)
        k0 = np.bincount(ii, weights=R, minlength=c.size).astype(np.int64)
    k = preisach_rows(u, edges, k0)
    return (jj[None, :] < k[:, ii]).astype(np.float64)


class PreisachOperator(OperatorBase):
    """g[k] = sum_{j <= i} mu_ij (R_ij[k] - R_ij[-1]), relays on the triangle (docs/hysteresis.md),
    computed in the row form g = sum_i P_i(k_i) - P_i(k_i[-1]) (P_i the prefix sums of row i)."""

    def __init__(self, params: PreisachParams):
        check_params(params, "<operator>", "preisach")
        self.params = params
        c = preisach_centres(params.edges)
        self.k0 = _initial_counts(c)
        N = c.size
        # prefix sums P_i(m), m = 0..i+1, padded to N + 1 columns
        self.P = np.zeros((N, N + 1))
        w = params.weights
        for i in range(N):
            row = w[i * (i + 1) // 2: i * (i + 1) // 2 + i + 1]
            self.P[i, 1:i + 2] = np.cumsum(row)
            self.P[i, i + 2:] = self.P[i, i + 1]
        self.g0 = float(np.sum(self.P[np.arange(N), self.k0]))
        self.reset()

    def reset(self) -> None:
        self.state = self.k0.copy()
        self.last_u = 0.0

    def _h(self, u):
        if u.size == 0:
            return np.zeros(0)
        k = preisach_rows(u, self.params.edges, self.state)
        self.state = k[-1].copy()
        g = self.P[np.arange(k.shape[1])[None, :], k].sum(axis=1) - self.g0
        return g + self._linear(u)

    def run(self, u) -> np.ndarray:
        return self._h(as_input(u))
