"""The regressor columns of the hysteresis fit and the fit of one candidate class / size
(:mod:`piezo_uio.identification.hysteresis_fit` chooses among them): play outputs, polynomial terms,
everett cell fractions and Preisach relay states over a log from its initial state, through D,
decimated; bounded least squares with creep by alternation."""

from __future__ import annotations

import math

import numpy as np
import scipy.signal

from piezo_uio.hysteresis.everett import everett_cell_columns
from piezo_uio.hysteresis.play import play_columns, play_forget_sample, play_outputs, poly_columns
from piezo_uio.hysteresis.preisach import preisach_centres, preisach_rows
from piezo_uio.identification.bounded_lsq import bounded_lsq
from piezo_uio.identification.start_prediction import decay_samples
from piezo_uio.model.hysteresis_params import APIParams, CreepParams, EverettParams, PIParams, PreisachParams

__all__ = ["CREEP_TAUS", "CREEP_MAX_GAIN", "API_POWERS", "Columns", "fit_class", "pi_thresholds"]

CREEP_TAUS = (0.01, 0.1, 1.0)  #: [s] fixed creep time constants (log grid)
CREEP_MAX_GAIN = 0.25  #: bound of every creep gain
CREEP_MIN_GAIN = 0.0
PREISACH_RIDGE = 1e-5  #: ridge on the relay weights (times the mean squared scaled column norm)
PREISACH_SMOOTH = 1e-3  #: penalty on differences of neighbouring cells (same scale)
API_POWERS = (2, 3, 4)
_CREEP_ITERATIONS = 3


PI_SPACING = 1.55  #: exponent p of the PI thresholds r_k = A (k / n)^p


def pi_thresholds(amplitude: float, n: int) -> np.ndarray:
    """The thresholds of an n-hysteron PI on a log of largest |u| ``amplitude``: r_k = A (k / n)^p,
    k = 0..n-1, p = PI_SPACING (r_0 = 0 is the linear term; every play is exercised). Denser near 0
    than a uniform grid: the small thresholds shape the start of every branch after a reversal, where
    a loop bends most (the measured loop of tools/measured_loop.py: 0.348 % held-out with p = 1.55,
    15 hysterons chosen, against 0.359 % with p = 1, 20 hysterons chosen)."""
    return amplitude * (np.arange(n) / n) ** PI_SPACING


class Columns:
    """Regressor columns of one transfer over the log, from the state of an earlier excursion (the
    ``prefix`` ahead of the log: :mod:`piezo_uio.hysteresis.initial_state`), passed through D and
    taken at the decimated ``rows`` of the log (computed once per class / size).

    ``reference``: the Columns of the same log, rows and dynamics from another earlier excursion (a
    prefix of the same length). The operators forget their initial state at a known sample of the log
    (the plays when their clip interval closes, the everett memory at the largest voltage, a
    polynomial at once); from there on the inputs of both column sets agree, and once the filter's free
    response of the difference is below rounding (``start_prediction.decay_samples``) so do the columns: only the head of
    the log before that is computed, the rest is the reference's. A block the reference has not computed
    is computed in full."""

    def __init__(self, u, prefix, dyn, Ts, rows, thresholds=None, reference: "Columns | None" = None):
        self.log = u
        self.u = np.r_[prefix, u]
        self.p = prefix.size
        self.dyn = dyn  # None, (b, a) for lfilter from rest over prefix + log, or a callable on the log
        self.Ts = Ts
        self.rows = rows
        self.ext_rows = rows + self.p
        self.step = int(rows[1] - rows[0]) if rows.size > 1 else 1
        self.thresholds = thresholds
        self.lo, self.hi = float(np.min(u)), float(np.max(u))
        self._cache: dict = {}
        self.ref = None
        if (reference is not None and reference.log is u and reference.p == self.p and not callable(dyn)
                and reference.dyn is dyn and reference.rows is rows and reference.thresholds is thresholds):
            self.ref = reference
            self._decay = reference._decay
        else:
            self._decay = None if callable(dyn) else (0 if dyn is None else decay_samples(dyn[1]))

    def filt(self, x) -> np.ndarray:
        if self.dyn is None:
            return np.asarray(x, float)[self.ext_rows]
        if callable(self.dyn):
            return np.asarray(self.dyn(np.asarray(x, float)[self.p:]), float)[self.rows]
        return scipy.signal.lfilter(*self.dyn, x)[self.ext_rows]

    def _head(self, key, forget: int):
        """(samples of the extended input to compute, its rows) when the block ``key`` can be taken from
        the reference after the log's sample ``forget`` (where the operator has forgotten its initial
        state); None to compute it in full."""
        if self.ref is None or key not in self.ref._cache or self._decay is None or self._decay < 0:
            return None
        L = self.p + forget + self._decay
        if L >= self.u.size:
            return None
        return L, int(np.searchsorted(self.ext_rows, L))

    def _with_head(self, key, forget, full, head):
        """The block ``key``: ``full()`` in full, or ``head(L)`` (its columns at the rows before the
        extended sample L) over the head, the rest from the reference."""
        h = self._head(key, forget)
        if h is None:
            return full()
        L, nr = h
        ref = self.ref._cache[key]
        cols = ref[-1].copy()
        cols[:nr] = head(L, nr)
        return ref[:-1] + (cols,)

    def pi(self, n):
        key = ("pi", n)
        if key not in self._cache:
            r = (pi_thresholds(float(np.max(np.abs(self.log))), n) if self.thresholds is None
                 else np.asarray(self.thresholds, float))

            def full():
                if callable(self.dyn):
                    S = play_outputs(self.u, r)
                    return r, np.column_stack([self.filt(S[:, i]) for i in range(r.size)])
                return r, play_columns(self.u, r, self.dyn, self.ext_rows)

            def head(L, nr):
                return play_columns(self.u[:L], r, self.dyn, self.ext_rows[:nr])

            self._cache[key] = self._with_head(key, self._play_forget(r), full, head)
        return self._cache[key]

    def _play_forget(self, r) -> int:
        """The log's first sample from which every play of thresholds r has forgotten its state there
        (its clip interval closed: the plays from the lowest and the highest state agree), or the log's
        length."""
        if self.ref is None:
            return self.log.size
        key = ("forget", tuple(np.asarray(r, float).tolist()))
        if key not in self.ref._cache:
            self.ref._cache[key] = play_forget_sample(self.log, r)
        return self.ref._cache[key]

    def poly(self):
        key = ("poly",)
        if key not in self._cache:
            def full():
                if callable(self.dyn):
                    return (np.column_stack([self.filt(self.u ** p) for p in API_POWERS]),)
                return (poly_columns(self.u, API_POWERS, self.dyn, self.ext_rows),)

            def head(L, nr):
                return poly_columns(self.u[:L], API_POWERS, self.dyn, self.ext_rows[:nr])

            self._cache[key] = self._with_head(key, 0, full, head)  # (the log's part does not depend on it)
        return self._cache[key][0]

    def everett(self, N):
        key = ("everett", N)
        if key not in self._cache:
            # the calibrated range exactly (the relays saturate outside it; no centre rule for everett)
            edges = np.linspace(self.lo, self.hi, N + 1)

            def full():
                if self.dyn is None or not callable(self.dyn):
                    # the cells and the linear term (the last column) through D at the rows, one pass
                    return edges, everett_cell_columns(self.u, edges, filt=self.dyn, rows=self.ext_rows, linear=True)
                cols = np.empty((self.rows.size, N * (N + 1) // 2 + 1))
                full = everett_cell_columns(self.u, edges)
                cols[:, :-1] = np.column_stack([self.filt(full[:, q]) for q in range(full.shape[1])])
                cols[:, -1] = self.filt(self.u)
                return edges, cols

            def head(L, nr):
                return everett_cell_columns(self.u[:L], edges, filt=self.dyn, rows=self.ext_rows[:nr], linear=True)

            # the memory holds only the largest voltage (the upper edge) once the log reaches it: every
            # earlier turning point is wiped out (the prefix lies in the log's range and 0)
            forget = int(np.argmax(self.log)) + 1 if self.lo <= 0.0 <= self.hi else self.log.size
            self._cache[key] = self._with_head(key, forget, full, head)
        return self._cache[key]

    def preisach(self, N):
        key = ("preisach", N)
        if key not in self._cache:
            edges = np.linspace(self.lo, self.hi, N + 1)
            c = preisach_centres(edges)
            h = edges[1] - edges[0]
            if np.any(np.abs(c) < 1e-6 * h):  # no centre at 0 (docs/hysteresis.md)
                edges = edges + 0.25 * h
            c = preisach_centres(edges)
            k = preisach_rows(self.u, edges)
            ii, jj = np.tril_indices(N)
            # relay states relative to the demagnetised state R0
            R0 = (c[ii] + c[jj] < 0.0).astype(float)
            cols = np.empty((self.rows.size, ii.size + 1))
            for q in range(ii.size):
                x = (jj[q] < k[:, ii[q]]).astype(float) - R0[q]
                cols[:, q] = self.filt(x) if np.any(x) else 0.0
            cols[:, -1] = self.filt(self.u)
            self._cache[key] = (edges, cols)
        return self._cache[key]


def fit_class(cols: Columns, y_rows, kind, size, creep, sign, fit_rows, offset_col, sample_time, reference=None):
    """(params, offset, prediction at every row) for one candidate fitted on the rows ``fit_rows``.
    ``reference``: the Columns of the same log and rows from another initial state, fitted before with
    this kind and size on the same rows (its Gram blocks are updated on the rows that differ)."""
    if kind in ("pi", "api"):
        r, P = cols.pi(size)
        if kind == "pi":
            X = P
        else:  # (kept with the columns: the Gram blocks of fit_class's cache belong to this array)
            X = cols._cache.get(("api", size))
            if X is None:
                X = cols._cache[("api", size)] = np.column_stack([P, cols.poly()])
        nb = size  # sign-bounded columns
    else:
        edges, X = cols.everett(size) if kind == "everett" else cols.preisach(size)
        nb = X.shape[1] - 1
    ncore = X.shape[1]
    lb = np.full(ncore, -np.inf)
    ub = np.full(ncore, np.inf)
    if sign > 0:
        lb[:nb] = 0.0
    else:
        ub[:nb] = 0.0
    penalty = (size, PREISACH_RIDGE, PREISACH_SMOOTH) if kind in ("preisach", "everett") else None

    def make(theta, gains):
        cr = CreepParams(list(CREEP_TAUS), gains) if gains is not None else None
        if kind == "pi":
            return PIParams(r, _clean(theta[:size], sign), cr)
        if kind == "api":
            return APIParams(r, _clean(theta[:size], sign), theta[size:ncore], cr)
        cls = EverettParams if kind == "everett" else PreisachParams
        return cls(edges, _clean(theta[:nb], sign), cr, linear=float(theta[nb]))

    # the Gram blocks of the core columns on the fitted rows, shared by every solve below and by the
    # other candidate of this kind and size (with / without creep)
    yf = y_rows[fit_rows]
    G0, b0 = _gram(cols, (kind, size, "gram"), X, y_rows, fit_rows, reference)
    nfit = int(np.count_nonzero(fit_rows))
    noff = int(offset_col is not None)

    def solve(Z):
        """(theta over [core columns, creep columns Z (rows, m) or none, offset]) on the fitted rows. Only
        the few extra columns are touched: their Gram blocks from the extra columns zeroed off the fitted
        rows (X' E_f without copying X's rows), the core block cached; the rows themselves only when the
        Gram matrix is not numerically positive definite (bounded_lsq's QR)."""
        parts = ([] if Z is None else [Z]) + ([offset_col[:, None]] if noff else [])
        m = 0 if Z is None else Z.shape[1]
        # creep gains in [0, CREEP_MAX_GAIN] each (a creep of a few % is physical and goes the way of the
        # step; the bound stops the modes from fitting what is not creep), the offset free
        lba = np.r_[lb, np.full(m, CREEP_MIN_GAIN), np.full(noff, -np.inf)]
        uba = np.r_[ub, np.full(m, CREEP_MAX_GAIN), np.full(noff, np.inf)]
        if not parts:
            return bounded_lsq(lambda: X[fit_rows], yf, lba, uba, penalty, gram=(G0, b0), n_rows=nfit), None
        E = np.column_stack(parts)
        Ef = np.where(fit_rows[:, None], E, 0.0)
        XtE = X.T @ Ef
        G = np.block([[G0, XtE], [XtE.T, Ef.T @ Ef]])
        th = bounded_lsq(lambda: np.column_stack([X, E])[fit_rows], yf, lba, uba, penalty,
                         gram=(G, np.r_[b0, Ef.T @ y_rows]), n_rows=nfit)
        return th, E

    theta, E = solve(None)
    gains = None
    if creep:
        for _ in range(_CREEP_ITERATIONS):
            # the creep columns D[Z_m[h]] = Z_m[D[h]] (LTI operators commute), with D[h] the current
            # prediction on the fitted rows and Z_m run at the rows' spacing (its time constants,
            # >= 10 ms, are long against it)
            dh = X @ theta[:ncore]
            Z = []
            for tau in CREEP_TAUS:
                am = math.exp(-sample_time * cols.step / tau)
                # from the fixed point on the first row (the actuator rested in its initial state)
                Z.append(scipy.signal.lfilter([1 - am], [1, -am], dh, zi=[am * dh[0]])[0])
            th, E = solve(np.column_stack(Z))
            theta, gains = th[:ncore], th[ncore:ncore + len(CREEP_TAUS)]
            if offset_col is not None:
                theta = np.r_[theta, th[-1]]
        gains = [float(g) for g in gains]
    else:
        th = theta
    pred = X @ th[:ncore] + (E @ th[ncore:] if E is not None else 0.0)
    offset = float(theta[-1]) if offset_col is not None else 0.0
    return make(theta, gains), offset, pred


def _gram(cols, key, X, y_rows, fit_rows, reference=None):
    """(X_f' X_f, X_f' y_f) of the columns X on the rows ``fit_rows``, kept in ``cols`` under ``key`` per
    set of rows. Computed from one already there when it can be: on a subset of these rows, only the
    rows added (the refit on every excitation row after the held-out fit); from ``reference`` (Columns
    of another initial state) on the same rows, only the rows whose columns differ (the head of the log
    before the operators forget their initial state): G = G_ref - H_ref' H_ref + H' H. The same sums to
    rounding, in another order."""
    grams = cols._cache.setdefault(key, [])
    for mask, X0, G, b in grams:
        if X0 is X and np.array_equal(mask, fit_rows):
            return G, b
    G = b = None
    for mask, X0, G1, b1 in grams:
        if X0 is X and not np.any(mask & ~fit_rows):  # a subset of the rows: add the others
            add = fit_rows & ~mask
            Xa = X[add]
            G, b = G1 + Xa.T @ Xa, b1 + Xa.T @ y_rows[add]
            break
    if G is None and reference is not None:
        for mask, Xr, G1, b1 in reference._cache.get(key, []):
            if Xr.shape == X.shape and np.array_equal(mask, fit_rows):
                head = fit_rows & np.any(X != Xr, axis=1)
                H, Hr, yh = X[head], Xr[head], y_rows[head]
                G, b = G1 - Hr.T @ Hr + H.T @ H, b1 - Hr.T @ yh + H.T @ yh
                break
    if G is None:
        Xf = X[fit_rows]
        G, b = Xf.T @ Xf, Xf.T @ y_rows[fit_rows]
    grams.append((fit_rows.copy(), X, G, b))
    return G, b


def _clean(w, sign):
    w = np.asarray(w, float).copy()
    w[np.abs(w) < 1e-15 * max(float(np.max(np.abs(w))), 1e-300)] = 0.0
    # the bounds hold to rounding: clip tiny opposite-sign values
    if sign > 0:
        w[w < 0] = 0.0
    else:
        w[w > 0] = 0.0
    return w
