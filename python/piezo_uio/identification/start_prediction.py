"""One model's displacement over a log from many initial states, without running the whole log for each
(the search of the initial state with the chosen model, :mod:`piezo_uio.identification.hysteresis_fit`).

The prediction from the state of an earlier excursion w (:mod:`piezo_uio.hysteresis.initial_state`) is
D[Gamma_w(u)], D at rest on its first sample. The operator forgets its initial state at a known sample
F of the log (the plays when their clip interval closes, the everett memory at the largest voltage);
from there on Gamma_w and Gamma of a reference state differ only by their creep modes, which decay
freely (mode m as a_m^k), and D turns a geometric sequence a^k into H(a) a^k once its own free response
has decayed. So the difference to the reference prediction is computed exactly on the head of the log
(up to F, then while D's free response is above rounding) and in closed form after it: the same numbers
to rounding, at the cost of the head.
"""

from __future__ import annotations

import math

import numpy as np

from piezo_uio.hysteresis.initial_state import at_rest_filter, core_operator, gamma_rows
from piezo_uio.hysteresis.play import play_forget_sample

__all__ = ["StartPrediction", "decay_samples", "forget_sample"]

#: relative size of a filter's free response (after its input changed) below which it is rounding: a
#: prediction or a regressor column computed on a head of the log is the full computation to this
#: (StartPrediction; hysteresis_columns.Columns, ``reference``)
_ROUNDING = 1e-16


def decay_samples(a) -> int:
    """Samples until the free response of the denominator ``a`` is below _ROUNDING (-1: it does not decay)."""
    a = np.atleast_1d(np.asarray(a, float))
    if a.size <= 1:
        return 0
    rho = float(np.max(np.abs(np.roots(a))))
    if not rho < 1.0:
        return -1
    if rho == 0.0:
        return a.size
    return int(math.ceil(math.log(_ROUNDING) / math.log(rho))) + a.size


def forget_sample(params, u) -> int | None:
    """The first sample of the log u from which the hysteresis of ``params`` (creep aside) no longer
    depends on its initial state, or None when that is not known (or never)."""
    kind = getattr(params, "kind", "pi")
    if kind in ("pi", "api"):
        return play_forget_sample(u, params.thresholds)
    if kind == "everett":
        lo, hi = float(np.min(u)), float(np.max(u))
        e = np.asarray(params.edges, float)
        # the memory holds only the upper edge once the log reaches it (every turning point wiped out),
        # when the log spans the edges (and 0, where the earlier excursion starts)
        if e[0] >= lo and e[-1] <= hi and lo <= 0.0 <= hi:
            return int(np.flatnonzero(u >= e[-1])[0]) + 1
    return None


class StartPrediction:
    """``pred(w)``: D[Gamma_w(u)] at ``rows`` for the model ``params`` from the state of an earlier
    excursion w, D = (b, a) for lfilter (unit DC gain) or None; the same numbers (to rounding) as
    ``at_rest_filter(b, a)(gamma_from(params, ts, u, w))[rows]``, which it computes when the shortcut
    does not apply."""

    def __init__(self, params, sample_time: float, u, dyn, rows, w_ref: float = 0.0):
        self.params, self.ts, self.u, self.rows = params, float(sample_time), np.asarray(u, float), rows
        self.b, self.a = (None, None) if dyn is None else (np.asarray(dyn[0], float), np.asarray(dyn[1], float))
        self.filt = at_rest_filter(self.b, self.a)
        forget = forget_sample(params, self.u)
        decay = 0 if dyn is None else decay_samples(self.a)
        self.L = None
        if forget is not None and decay >= 0 and forget + 2 * decay < self.u.size:
            self.L, self.decay = max(forget, 1), decay
            self.ref = self._full(w_ref)
            self.g_ref, self.z_ref = self._head(w_ref)

    def _full(self, w):
        dyn = None if self.b is None else (self.b, self.a)
        return gamma_rows(self.params, self.ts, self.u, w, dyn, self.rows)

    def _head(self, w):
        op = core_operator(self.params, self.ts, w, float(self.u[0]))
        g = op.run(self.u[:self.L])
        return g, (np.array(op.creep_state, float) if self.params.creep is not None else None)

    def __call__(self, w) -> np.ndarray:
        if self.L is None:
            return self._full(w)
        L, T = self.L, self.decay
        g, z = self._head(w)
        n = min(self.u.size, L + T)
        dg = np.zeros(n)
        dg[:L] = g - self.g_ref
        tail_modes = []
        if z is not None:  # creep modes: z_m decays freely after the head (the hysteresis agrees there)
            cr = self.params.creep
            a_m = np.exp(-self.ts / np.asarray(cr.time_constants, float))
            k = np.arange(1, n - L + 1)
            for am, c, d in zip(a_m, cr.gains, z - self.z_ref):
                if c != 0.0 and d != 0.0:
                    dg[L:] += c * d * am ** k
                    tail_modes.append((am, c * d))
        dp = self.filt(dg)  # (linear: D at rest on the difference's first sample)
        out = self.ref.copy()
        head = self.rows < n
        out[head] += dp[self.rows[head]]
        if tail_modes and n < self.u.size:
            k = self.rows[~head] - L + 1
            extra = np.zeros(k.size)
            for am, cd in tail_modes:
                extra += self._gain(am) * cd * am ** k
            # D[dg - dg[0]] + dg[0] after D's free response: H(a) a^k per mode (the constant's step is 1)
            out[~head] += extra
        return out

    def _gain(self, z: float) -> float:
        """D's response to the geometric sequence z^k (once its free response has decayed): H(z)."""
        if self.b is None:
            return 1.0
        zi = z ** -np.arange(max(self.b.size, self.a.size), dtype=float)
        return float(np.dot(self.b, zi[:self.b.size]) / np.dot(self.a, zi[:self.a.size]))
