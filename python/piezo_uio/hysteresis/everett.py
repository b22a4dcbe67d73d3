"""The continuous Preisach model (docs/hysteresis.md, "everett"): the Everett function E(a, b) of the
cells, the turning-point memory (wiping-out, capacity N + 34), the vectorised trace of the memory over
a signal, the regressor columns of a fit, and the operator.

The memory is followed by one pass over the samples that records, per sample, the frozen part of the
output and the start of the moving branch; the moving term E(x, P) is then evaluated for all samples at
once (:func:`everett_trace`).
"""

from __future__ import annotations

import math

import numpy as np

from piezo_uio.hysteresis.base import OperatorBase, as_input, held_input, lfilter
from piezo_uio.model.conventions import EVERETT_EXTRA_MEMORY
from piezo_uio.model.hysteresis_params import EverettParams, check_params

__all__ = ["everett_trace", "everett_cell_columns", "EverettOperator"]


class _EverettTables:
    """What E(a, b) needs (docs/hysteresis.md, "everett"): the edges, the off-diagonal prefix table
    C[p, q] = sum_{q <= j < i < p} mu_ij ((N+1) x (N+1); E's off-diagonal part is its bilinear
    interpolation at the fractional cell indices of a and b) and the diagonal masses with their prefix
    sums."""

    def __init__(self, edges, weights):
        e = np.asarray(edges, dtype=np.float64)
        w = np.asarray(weights, dtype=np.float64)
        N = e.size - 1
        M = np.zeros((N, N))
        ii, jj = np.tril_indices(N)
        M[ii, jj] = w
        self.diag = np.diag(M).copy()
        off = np.tril(M, -1)
        S = np.zeros((N, N + 1))
        S[:, :N] = np.cumsum(off[:, ::-1], axis=1)[:, ::-1]  # S[i, q] = sum_{j >= q} M[i, j], j < i
        C = np.zeros((N + 1, N + 1))
        C[1:, :] = np.cumsum(S, axis=0)
        self.C = C
        self.dcum = np.r_[0.0, np.cumsum(self.diag)]
        self.e = e
        self.h = np.diff(e)
        self.N = N
        self.elist = e.tolist()
        self.capacity = N + EVERETT_EXTRA_MEMORY
        self.tril = np.tril_indices(N)
        self.diag_flat = np.flatnonzero(self.tril[0] == self.tril[1])

    def locate(self, x):
        """(cell index, position in the cell in [0, 1]) of clipped values x (array)."""
        i = np.clip(np.searchsorted(self.e, x, side="right") - 1, 0, self.N - 1)
        return i, np.clip((x - self.e[i]) / self.h[i], 0.0, 1.0)

    def E(self, a, b) -> np.ndarray:
        """E(a, b) for arrays a >= b (clipped to the edges)."""
        a = np.clip(np.asarray(a, dtype=np.float64), self.e[0], self.e[-1])
        b = np.clip(np.asarray(b, dtype=np.float64), self.e[0], self.e[-1])
        ia, s = self.locate(a)
        ib, t = self.locate(b)
        C = self.C
        off = ((1 - s) * (1 - t) * C[ia, ib] + s * (1 - t) * C[ia + 1, ib] + (1 - s) * t * C[ia, ib + 1]
               + s * t * C[ia + 1, ib + 1])
        same = ia == ib
        d_same = self.diag[ia] * np.maximum(s - t, 0.0) ** 2
        d_apart = (self.dcum[ia] - self.dcum[np.minimum(ib + 1, ia)] + self.diag[ia] * s * s
                   + self.diag[ib] * (1 - t) ** 2)
        return off + np.where(same, d_same, d_apart)

    def E1(self, a: float, b: float) -> float:
        return float(self.E(np.array([a]), np.array([b]))[0])


class _EverettMemory:
    """The turning-point memory of docs/hysteresis.md ("everett"), one sample at a time: m (turning
    points m_0..m_n, m_n the moving end) and C (partial sums C_0..C_{n-1}; [0] at n = 0)."""

    def __init__(self, tables: _EverettTables):
        self.t = tables
        e = tables.elist
        N = tables.N
        self.m = [e[0]]
        self.C = [0.0]
        seq = []
        k = 0
        while True:
            if not e[N - k] > 0.0:
                break
            seq.append(e[N - k])
            if not e[k + 1] < 0.0:
                break
            seq.append(e[k + 1])
            k += 1
        seq.append(0.0)
        for x in seq:
            self.step(x)

    def term(self, q: int) -> float:
        m = self.m
        if q % 2:
            return self.t.E1(m[q], m[q - 1])
        return -self.t.E1(m[q - 1], m[q])

    def step(self, x: float) -> None:
        e = self.t.elist
        _update(self.m, self.C, min(max(x, e[0]), e[-1]), self.t.capacity, self.t.E1)

    def output(self) -> float:
        n = len(self.m) - 1
        return 0.0 if n == 0 else self.C[n - 1] + self.term(n)

    def snapshot(self):
        return list(self.m), list(self.C)

    def restore(self, snap) -> None:
        self.m, self.C = list(snap[0]), list(snap[1])


def _events_of(m, C):
    """The event bookkeeping of a memory: (Cid, parent, a, b, sign) lists, Cid[k] the event of C[k];
    the existing partial sums become the first events (their (a, b, sign) from the turning points)."""
    Cid, parent, ea, eb, es = [], [], [], [], []
    for k in range(len(C)):
        if k == 0:
            parent.append(-1); ea.append(0.0); eb.append(0.0); es.append(0.0)
        else:
            a, b, sg = (m[k], m[k - 1], 1.0) if k % 2 else (m[k - 1], m[k], -1.0)
            parent.append(Cid[k - 1]); ea.append(a); eb.append(b); es.append(sg)
        Cid.append(len(ea) - 1)
    return Cid, parent, ea, eb, es


def _reversal(m, C, x, cap, E1, book=None) -> None:
    """Rule 2 of docs/hysteresis.md ("everett"): freeze the moving end m_n and append x (first the
    innermost loop forgotten when the memory is full); ``book`` (from _events_of) records the event."""
    n = len(m) - 1
    if n == 0:
        m.append(x)
        return
    if n + 2 > cap:
        del m[n - 1:n + 1]
        del C[n - 1]
        if book is not None:
            del book[0][n - 1]
        m.append(x)
        return
    a, b, sg = (m[n], m[n - 1], 1.0) if n % 2 else (m[n - 1], m[n], -1.0)
    C.append(C[n - 1] + sg * E1(a, b))
    if book is not None:
        Cid, parent, ea, eb, es = book
        parent.append(Cid[n - 1]); ea.append(a); eb.append(b); es.append(sg)
        Cid.append(len(ea) - 1)
    m.append(x)


def _update(m, C, x, cap, E1, book=None) -> None:
    """Rules 1-4 of docs/hysteresis.md ("everett") for one clipped, finite input x: the memory (m, C)
    updated in place; ``book`` (from _events_of) follows the partial sums."""
    n = len(m) - 1
    if x == m[n]:
        return
    rising = n % 2 == 1
    if n == 0 or (rising and x < m[n]) or (not rising and x > m[n]):
        _reversal(m, C, x, cap, E1, book)
    else:
        m[n] = x
    n = len(m) - 1
    rising = n % 2 == 1
    while n >= 3 and ((rising and x >= m[n - 2]) or (not rising and x <= m[n - 2])):
        del m[n - 2:n]
        del C[n - 2:n]
        if book is not None:
            del book[0][n - 2:n]
        n -= 2


def _everett_trace_loop(u, tables: _EverettTables, memory: "_EverettMemory", events: bool = False):
    """The per-sample form of :func:`everett_trace` (the test of its vectorised form). One pass of the
    everett memory over u (clipped; non-finite samples hold), from ``memory`` (updated in place).
    Returns (frozen (N,), a (N,), b (N,), sign (N,)): the output is F[k] = frozen[k] + sign[k] E(a[k], b[k]) (a rise from the minimum P = m_{n-1}: a = x, b = P,
    sign +1; a fall from the maximum P: a = P, b = x, sign -1; n = 0: sign 0).

    With ``events=True`` it also returns (event_level, event_parent, event_a, event_b, event_sign,
    level_at_sample): every frozen partial sum C as an event (parent event + sign E(a, b)) and, per
    sample, the event whose C is the sample's frozen part, for the regressor columns of a fit
    (:func:`everett_cell_columns`)."""
    lo, hi = tables.elist[0], tables.elist[-1]
    cap = tables.capacity
    m, C = memory.m, memory.C
    n_s = len(u)
    frozen = np.empty(n_s)
    A = np.empty(n_s)
    B = np.empty(n_s)
    sgn = np.empty(n_s)
    book = _events_of(m, C) if events else None
    Cid, ev_parent, ev_a, ev_b, ev_s = book if events else ([], [], [], [], [])
    level = np.empty(n_s, dtype=np.int64) if events else None
    E1 = tables.E1
    uu = np.asarray(u, dtype=np.float64).tolist()
    for k, x in enumerate(uu):
        if x == x and x not in (math.inf, -math.inf):
            _update(m, C, lo if x < lo else (hi if x > hi else x), cap, E1, book)
        n = len(m) - 1
        if n == 0:
            frozen[k], A[k], B[k], sgn[k] = 0.0, lo, lo, 0.0
            if events:
                level[k] = Cid[0]
        else:
            frozen[k] = C[n - 1]
            if n % 2:
                A[k], B[k], sgn[k] = m[n], m[n - 1], 1.0
            else:
                A[k], B[k], sgn[k] = m[n - 1], m[n], -1.0
            if events:
                level[k] = Cid[n - 1]
    if not events:
        return frozen, A, B, sgn
    ev = (np.array(ev_parent, dtype=np.int64), np.array(ev_a), np.array(ev_b), np.array(ev_s))
    return frozen, A, B, sgn, ev, level


def everett_trace(u, tables: _EverettTables, memory: "_EverettMemory", events: bool = False):
    """One pass of the everett memory over u (clipped; non-finite samples hold), from ``memory``
    (updated in place). Returns (frozen (N,), a (N,), b (N,), sign (N,)): the output is
    F[k] = frozen[k] + sign[k] E(a[k], b[k]) (a rise from the minimum P = m_{n-1}: a = x, b = P,
    sign +1; a fall from the maximum P: a = P, b = x, sign -1; n = 0: sign 0).

    With ``events=True`` it also returns ((parent, a, b, sign) of every frozen partial sum C as an
    event: its parent event + sign E(a, b); level (N,): per sample, the event whose C is the sample's
    frozen part), for the regressor columns of a fit (:func:`everett_cell_columns`).

    Exactly the per-sample rules of docs/hysteresis.md, taken a monotone run of the input at a time:
    within a run only the moving end changes, and the wiping-out points are where the (monotone) run
    passes the older turning points, found by a binary search; so the Python work is per run and per
    wiped pair, not per sample."""
    lo, hi = tables.elist[0], tables.elist[-1]
    cap = tables.capacity
    m, C = memory.m, memory.C
    u = np.asarray(u, dtype=np.float64)
    n_s = u.size
    frozen = np.empty(n_s)
    A = np.empty(n_s)
    B = np.empty(n_s)
    sgn = np.empty(n_s)
    level = np.empty(n_s, dtype=np.int64) if events else None
    book = _events_of(m, C) if events else None
    Cid, ev_parent, ev_a, ev_b, ev_s = book if events else ([], [], [], [], [])
    if n_s == 0:
        out = (frozen, A, B, sgn)
        if not events:
            return out
        return out + ((np.array(ev_parent, dtype=np.int64), np.array(ev_a), np.array(ev_b), np.array(ev_s)), level)
    E1 = tables.E1
    # the clipped input, non-finite samples holding the last value (the memory's end before the first)
    x = np.clip(held_input(u, m[-1]), lo, hi)
    # monotone runs of z = [memory end, x...]: a run starts where the direction of change turns
    z = np.r_[m[-1], x]
    d = np.sign(np.diff(z))
    nz = np.flatnonzero(d != 0)
    # direction per sample, forward-filled over repeated values (0 before the first change)
    di = np.maximum.accumulate(np.where(d != 0, np.arange(n_s), -1))
    dirs = np.where(di >= 0, d[np.maximum(di, 0)], 0.0)
    starts = nz[np.r_[True, d[nz][1:] != d[nz][:-1]]] if nz.size else np.zeros(0, dtype=np.int64)
    bounds = np.r_[0, starts, n_s] if (starts.size == 0 or starts[0] != 0) else np.r_[starts, n_s]

    def fill(k0, k1):
        n = len(m) - 1
        if n == 0:
            frozen[k0:k1], A[k0:k1], B[k0:k1], sgn[k0:k1] = 0.0, lo, lo, 0.0
            if events:
                level[k0:k1] = Cid[0]
            return
        frozen[k0:k1] = C[n - 1]
        if n % 2:
            A[k0:k1], B[k0:k1], sgn[k0:k1] = x[k0:k1], m[n - 1], 1.0
        else:
            A[k0:k1], B[k0:k1], sgn[k0:k1] = m[n - 1], x[k0:k1], -1.0
        if events:
            level[k0:k1] = Cid[n - 1]

    for r in range(bounds.size - 1):
        k0, k1 = int(bounds[r]), int(bounds[r + 1])
        dr = dirs[k0]
        if dr != 0:
            xs = float(x[k0])
            n = len(m) - 1
            rising = n % 2 == 1
            if n == 0 or (rising and dr < 0) or (not rising and dr > 0):  # a reversal at k0
                _reversal(m, C, xs, cap, E1, book)
            # the run's samples, wiping out where x passes m[n-2]
            seg = x[k0:k1]
            pos = 0
            while True:
                n = len(m) - 1
                if n < 3:
                    break
                rising = n % 2 == 1
                t = m[n - 2]
                # first sample of the run at or beyond t (the run is monotone in its direction)
                j = int(np.searchsorted(seg, t, side="left")) if rising else int(np.searchsorted(-seg, -t, side="left"))
                j = max(j, pos)
                if j >= seg.size:
                    break
                fill(k0 + pos, k0 + j)
                pos = j
                del m[n - 2:n]
                del C[n - 2:n]
                if events:
                    del Cid[n - 2:n]
            fill(k0 + pos, k1)
            m[-1] = float(x[k1 - 1]) if len(m) > 1 else m[-1]
        else:
            fill(k0, k1)
    out = (frozen, A, B, sgn)
    if not events:
        return out
    ev = (np.array(ev_parent, dtype=np.int64), np.array(ev_a), np.array(ev_b), np.array(ev_s))
    return out + (ev, level)


def _cell_fractions(tables: _EverettTables, a, b, sign=None, transposed: bool = False) -> np.ndarray:
    """(len(a), N (N + 1) / 2): each cell's share of E(a, b) per unit mass (the regressors of E):
    s_i(a) r_j(b) off the diagonal, max(s_i(a) - (1 - r_i(b)), 0)^2 on it; times ``sign`` per row.
    ``transposed``: the (cells, len(a)) array instead (contiguous along the samples, for filtering)."""
    e, h = tables.e, tables.h
    a = np.clip(np.asarray(a, dtype=np.float64), e[0], e[-1])
    b = np.clip(np.asarray(b, dtype=np.float64), e[0], e[-1])
    S = np.clip((a[None, :] - e[:-1, None]) / h[:, None], 0.0, 1.0)  # (N, n)
    R = np.clip((e[1:, None] - b[None, :]) / h[:, None], 0.0, 1.0)
    D = np.maximum(S + R - 1.0, 0.0) ** 2
    if sign is not None:
        S *= sign[None, :]
        D *= sign[None, :]
    ii, jj = tables.tril
    out = S[ii]
    out *= R[jj]
    out[tables.diag_flat] = D
    return out if transposed else out.T


def everett_cell_columns(u, edges, filt=None, rows=None, chunk: int = 16384, linear: bool = False) -> np.ndarray:
    """The regressor columns of an everett fit: phi (len(rows), N (N + 1) / 2) with
    F - F_0 = phi @ mu for u from the demagnetised state (docs/hysteresis.md), so that the operator's
    output is ``phi @ weights + linear * u``. ``filt = (b, a)``: every column passed through that
    linear filter (scipy.signal.lfilter, from rest; its numbers to rounding) before ``rows`` (default:
    every sample) are taken. Increasing rows: in the compiled core; other rows: in numpy, in chunks of
    samples, so memory stays at chunk x cells. ``linear``: one more column, u itself (filtered, at the
    rows: the regressor of the linear term)."""
    u = as_input(u)
    e = np.asarray(edges, dtype=np.float64)
    N = e.size - 1
    ncell = N * (N + 1) // 2
    tab = _EverettTables(e, np.zeros(ncell))
    mem = _EverettMemory(tab)
    n0 = len(mem.m) - 1
    m_init = list(mem.m)
    n_c0 = len(mem.C)
    _, A, B, sg, ev, level = everett_trace(u, tab, mem, events=True)
    parent, ea, eb, es = ev
    # the cell fractions of every frozen partial sum (an event = its parent + sign E(a, b))
    V = np.zeros((parent.size, ncell))
    if parent.size > 1:
        Fr = _cell_fractions(tab, ea[1:], eb[1:]) * es[1:, None]
        for q in range(1, parent.size):
            V[q] = V[parent[q]] + Fr[q - 1]
    # F_0 per cell: the initial memory's frozen part (its last partial sum, event n_c0 - 1) + its moving term
    init = np.zeros(ncell)
    if n0 >= 1:
        a0, b0, s0 = ((m_init[n0], m_init[n0 - 1], 1.0) if n0 % 2 else (m_init[n0 - 1], m_init[n0], -1.0))
        init = V[n_c0 - 1] + s0 * _cell_fractions(tab, np.array([a0]), np.array([b0]))[0]
    rows = np.arange(u.size) if rows is None else np.asarray(rows, dtype=np.int64)
    fb = fa = None
    if filt is not None:
        fb, fa = (np.atleast_1d(np.asarray(x, dtype=np.float64)) for x in filt)
    if u.size and (rows.size < 2 or np.all(np.diff(rows) > 0)) and (
            rows.size == 0 or (rows[0] >= 0 and rows[-1] < u.size)):
        # the compiled core: the moving part and the frozen part V[level] - F_0 (piecewise constant) in one
        # pass over the samples, the cells whose input holds advanced a block at a time
        # (bindings/fit_kernels.cpp; lfilter's numbers to rounding)
        from piezo_uio import _core

        one = np.ones(1)
        return _core.everett_moving_columns(A, B, sg, e, one if fb is None else fb, one if fa is None else fa,
                                            rows, level=level, frozen=V - init[None, :], input=u if linear else None)
    # any other rows (or none): the same in numpy, chunk by chunk; the frozen part through the filter
    # as a sum of step responses (one per change of level, read at the rows: a rows x changes matrix
    # times the changes' vectors), or with the moving part when there are very many changes
    change = np.flatnonzero(np.diff(level)) + 1 if u.size else np.zeros(0, dtype=np.int64)
    change = np.r_[0, change] if u.size else change
    frozen_apart = rows.size * change.size <= 20_000_000  # the rows x changes matrix: <= 160 MB
    out = np.zeros((rows.size, ncell))
    if frozen_apart and u.size:
        delta = np.diff(np.vstack([init[None, :], V[level[change]]]), axis=0)  # (changes, cells)
        step = lfilter(fb, fa, np.ones(u.size)) if filt is not None else np.ones(u.size)
        lag = rows[:, None] - change[None, :]
        H = np.where(lag >= 0, step[np.maximum(lag, 0)], 0.0)
        out += H @ delta
    zi = None
    if filt is not None:
        zi = np.zeros((ncell, max(fa.size, fb.size) - 1))
    for c0 in range(0, u.size, chunk):
        c1 = min(u.size, c0 + chunk)
        part = _cell_fractions(tab, A[c0:c1], B[c0:c1], sg[c0:c1], transposed=True)  # (cells, samples)
        if not frozen_apart:
            part += (V[level[c0:c1]] - init[None, :]).T
        if filt is not None:
            part, zi = lfilter(fb, fa, part, axis=1, zi=zi)
        sel = (rows >= c0) & (rows < c1)
        out[sel] += part[:, rows[sel] - c0].T
    if linear:
        lin = (lfilter(fb, fa, u) if filt is not None else u)[rows] if u.size else np.zeros(rows.size)
        out = np.column_stack([out, lin])
    return out


class EverettOperator(OperatorBase):
    """g[k] = a_1 u[k] + F[k] - F_0: the continuous Preisach model of docs/hysteresis.md ("everett"),
    turning-point memory of capacity N + 34, from the demagnetised state."""

    def __init__(self, params: EverettParams):
        check_params(params, "<operator>", "everett")
        self.params = params
        self.tables = _EverettTables(params.edges, params.weights)
        self.reset()

    def reset(self) -> None:
        self.memory = _EverettMemory(self.tables)
        self.F0 = self.memory.output()
        self.last_u = 0.0

    def run(self, u) -> np.ndarray:
        u = as_input(u)
        if u.size == 0:
            return np.zeros(0)
        frozen, A, B, sg = everett_trace(u, self.tables, self.memory)
        F = frozen + sg * self.tables.E(A, B)
        g = F - self.F0
        return g + self._linear(u)
