"""Bounded linear least squares of the hysteresis fit: NNLS with sign splitting on the Cholesky factor
of the Gram matrix, BVLS when a finite bound is active, and the Preisach / everett penalty rows."""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
import scipy.optimize

__all__ = ["bounded_lsq"]


def _penalty_rows(N, ncols, lam_ridge, lam_smooth, m):
    """Rows of the Preisach penalty on the (unscaled) relay weights 0..N(N+1)/2-1: a ridge and the
    differences of every cell with its neighbours (i+1, j) and (i, j+1) of the triangle."""
    ii, jj = np.tril_indices(N)
    index = {(i, j): q for q, (i, j) in enumerate(zip(ii.tolist(), jj.tolist()))}
    rows = []
    nr = ii.size
    ridge = np.zeros((nr, ncols))
    ridge[np.arange(nr), np.arange(nr)] = math.sqrt(lam_ridge * m)
    rows.append(ridge)
    diffs = []
    for (i, j), q in index.items():
        for nb in ((i + 1, j), (i, j + 1)):
            if nb in index:
                diffs.append((q, index[nb]))
    D = np.zeros((len(diffs), ncols))
    for r, (a, b) in enumerate(diffs):
        D[r, a], D[r, b] = 1.0, -1.0
    rows.append(D * math.sqrt(lam_smooth * m))
    return np.vstack(rows)


def bounded_lsq(X, y, lb, ub, penalty=None, gram=None, n_rows=None):
    """Bounded least squares; ``penalty`` (N cells, ridge, smooth) adds the Preisach penalty rows,
    scaled like the data (the relay columns share one physical scale: the penalty acts on the
    unscaled weights, mean squared column norm m). ``gram`` = (X'X, X'y) when the caller has it (the
    same rows: a creep iteration reuses the core columns' blocks, see fit_class); X may then be a
    callable that returns the rows, with ``n_rows`` their number: the rows are needed only when the Gram
    matrix is not numerically positive definite (a QR of the rows instead)."""
    if callable(X):
        if gram is None or n_rows is None:
            raise ValueError("bounded_lsq: rows given as a callable need gram and n_rows")
        n = int(n_rows)
    else:
        n = X.shape[0]
    G, b = gram if gram is not None else (X.T @ X, X.T @ y)
    scale = np.sqrt(np.diag(G) / n)
    scale[scale == 0] = 1.0
    Gs = G / np.outer(scale, scale)
    bs = b / scale
    if penalty is not None:
        N, lam_r, lam_s = penalty
        nr = N * (N + 1) // 2
        m = float(np.sum(np.diag(G)[:nr]) / nr)  # mean squared column norm of the cells
        P = _penalty_rows(N, G.shape[0], lam_r, lam_s, m) / scale  # on scaled coefficients
        Gs = Gs + P.T @ P
    # the same objective on the triangular factor (||X t - y||^2 = ||R t - q||^2 + const): NNLS then
    # works on a p x p system instead of the rows
    tri = _cholesky(Gs, bs)
    if tri is None:  # not numerically positive definite: a QR of the scaled rows
        Xs = (X() if callable(X) else X) / scale
        yy = y
        if penalty is not None:
            Xs = np.vstack([Xs, P])
            yy = np.r_[y, np.zeros(P.shape[0])]
        R = np.linalg.qr(np.column_stack([Xs, yy]), mode="r")
        p = Xs.shape[1]
        tri = (R[:p, :p], R[:p, p])
    A, q = tri
    lo, hi = lb * scale, ub * scale
    x = _sign_nnls(A, q, lo, hi)
    if x is None:  # a finite box bound is active (creep gains): held on it, the rest by NNLS again
        x = _clamped_nnls(A, q, lo, hi)
    if x is None:  # that did not settle: the general bounded solver
        x = scipy.optimize.lsq_linear(A, q, bounds=(lo, hi), method="bvls", tol=1e-12).x
    return x / scale


def _clamped_nnls(A, b, lo, hi, iterations: int = 8):
    """min ||A x - b|| in the box when only a few finite bounds are active (the creep gains): the
    variables that leave the box are held on the bound they cross and the rest is solved again by
    :func:`_sign_nnls`; a held variable whose gradient points back into the box is released. None when
    this does not reach a point that satisfies the optimality conditions of the box."""
    n = A.shape[1]
    held = np.zeros(n, bool)
    val = np.zeros(n)
    finite = np.isfinite(lo) & (lo != 0) | np.isfinite(hi) & (hi != 0)
    for _ in range(iterations):
        free = ~held
        r = b - A[:, held] @ val[held]
        xf = _sign_nnls(A[:, free], r, np.where(finite[free], -np.inf, lo[free]),
                        np.where(finite[free], np.inf, hi[free]))
        if xf is None:
            return None
        x = val.copy()
        x[free] = xf
        out = free & ((x < lo) | (x > hi))
        grad = A.T @ (A @ x - b)
        # held on the upper bound: optimal while the cost still falls upwards (grad <= 0); on the lower
        # one while it falls downwards (grad >= 0)
        release = held & (((val >= hi) & (grad > 0)) | ((val <= lo) & (grad < 0)))
        if not out.any() and not release.any():
            return x
        held &= ~release
        held |= out
        val[out] = np.where(x[out] > hi[out], hi[out], lo[out])
    return None


def _cholesky(G, b):
    """(R, q) with R' R = G, R' q = b (R upper triangular), or None when G is not numerically
    positive definite."""
    try:
        L = np.linalg.cholesky(G)
    except np.linalg.LinAlgError:
        return None
    d = np.abs(np.diag(L))
    if not np.min(d) > 1e-7 * np.max(d):
        return None
    return L.T, scipy.linalg.solve_triangular(L, b, lower=True)


def _sign_nnls(A, b, lo, hi):
    """min ||A x - b|| with each x_i >= 0, <= 0 or free (bounds 0 / +-inf), by NNLS (compiled
    Lawson-Hanson: the same optimum as BVLS, ~40x faster on the Preisach's 300 columns): columns with
    x_i <= 0 are negated, a free x_i is split into two non-negative parts. Finite non-zero bounds are
    treated as free and checked on the solution: None when one is violated (the caller then solves the
    box problem)."""
    pos = (lo == 0) & (hi > 0)
    neg = (lo < 0) & (hi == 0)
    free = ~(pos | neg)
    cols = [A[:, pos | free], -A[:, neg], -A[:, free]]
    x_all, _ = scipy.optimize.nnls(np.column_stack(cols), b, maxiter=50 * A.shape[1])
    n1, n2 = int(np.sum(pos | free)), int(np.sum(neg))
    x = np.zeros(A.shape[1])
    x[pos | free] = x_all[:n1]
    x[neg] = -x_all[n1:n1 + n2]
    x[free] -= x_all[n1 + n2:]
    if np.any(x < lo) or np.any(x > hi):
        return None
    return x
