"""Independent reference of every observer, run equation by equation with its named gains.

It does not touch the runtime matrices (Ao, Bo, Co, Do, Cp, Dp): it applies the equations of the
method as written in :mod:`piezo_uio.observer.design` (Eq. 9-12 with H1, H2, G1, G2, G3, K and the filter; or the
Kalman predict/update with L), so comparing it with :func:`piezo_uio.reference.runtime_form.run_runtime_form` checks the composition.
A plain Python loop, written to be read, not to be fast.

Non-finite samples, as in the runtime: a delta[k] with a non-finite component is replaced by the
observer's prediction of it, a g[k] with a non-finite component by the last finite g (zeros before the
first); ``run`` returns the flags. A delta[k] component beyond ``limits.INPUT_LIMIT`` (1e6 um) is no
measurement: it is treated as a non-finite one (as the C++ step does).
"""

from __future__ import annotations

import numpy as np

from piezo_uio.limits import INPUT_LIMIT
from piezo_uio.observer.file import Observer, load_observer, observer_from_dict

__all__ = ["ReferenceObserver"]


def _held_g(gk, g_last):
    """(g used at this sample, held?): ``gk``, or ``g_last`` when ``gk`` has a non-finite component."""
    if np.all(np.isfinite(gk)):
        return gk, False
    return g_last, True


class ReferenceObserver:
    """``ReferenceObserver(observer | observer-file dict | path).run(delta (N, 2), g (N, 4))``."""

    def __init__(self, observer):
        if isinstance(observer, dict):
            observer = observer_from_dict(observer)
        elif not isinstance(observer, Observer):
            observer = load_observer(observer)
        self.method = observer.method
        self.Ts = float(observer.Ts)
        self.nx = int(observer.nx)
        self.gains = observer.gains

    # ---------------------------------------------------------------------------------------------
    def run(self, delta, g) -> dict:
        delta = np.asarray(delta, dtype=float)
        g = np.asarray(g, dtype=float)
        N = delta.shape[0]
        out = {"F_hat": np.empty((N, 2)), "delta_hat": np.empty((N, 2)), "x_hat": np.empty((N, self.nx)),
               "delta_replaced": np.zeros(N, dtype=bool), "g_held": np.zeros(N, dtype=bool)}
        (self._run_inverse if self.method in ("uio", "inverse") else self._run_kalman)(delta, g, out)
        return out

    def _run_inverse(self, delta, g, out):
        """Eq. 9-12, discrete (design module doc):

        delta'[k] = (delta[k] - delta[k-1]) / Ts,   beta[k-1] = Bw g[k-1]
        Fraw[k-1] = H1 delta[k-1] + H2 delta'[k] + G1 xhat[k-1] + G3 beta[k-1]     (G2 = 0)
        Fhat[k]   = filter: Cf xf + Df Fraw[k-1];  xf <- Af xf + Bf Fraw[k-1]      (each axis)
        xhat[k]   = Ad xhat[k-1] + beta[k-1] + BF Fx + K (delta[k-1] - C xhat[k-1])
                    Fx = Fraw[k-1] ("raw") or Fhat[k] ("filtered")
        A missing delta[k] is predicted with the force held at Fhat[k-1]:
        delta_pred = C (Ad xhat[k-1] + beta[k-1] + BF Fhat[k-1]).
        """
        G = self.gains
        H1, H2, G1, G2, G3, K = (np.asarray(G[k]) for k in ("H1", "H2", "G1", "G2", "G3", "K"))
        Ad, Bw, BF, C = (np.asarray(G[k]) for k in ("Ad", "Bw", "BF", "C"))
        if np.any(G2 != 0):
            raise NotImplementedError("G2 != 0: xhat' is not part of this discrete scheme")
        filt = G["filter"]
        Af, Bf, Cf, Df = (np.asarray(filt[k]) for k in ("Af", "Bf", "Cf", "Df"))
        feedback = G.get("feedback", "raw")
        Ts = self.Ts
        N = delta.shape[0]
        n = self.nx
        nf = Af.shape[0]
        F_hat, d_hat, x_hat, d_rep, g_held = (out[k] for k in ("F_hat", "delta_hat", "x_hat", "delta_replaced",
                                                                  "g_held"))
        xhat_prev = np.zeros(n)
        delta_prev = np.zeros(2)
        g_prev = np.zeros(4)
        g_last = np.zeros(4)
        Fhat_prev = np.zeros(2)
        xf = [np.zeros(nf), np.zeros(nf)]
        for k in range(N):
            gk, g_held[k] = _held_g(g[k], g_last)
            g_last = gk
            beta_prev = Bw @ g_prev
            dk = delta[k]
            if not np.all(np.abs(dk) <= INPUT_LIMIT):  # NaN, inf or beyond the input bound
                dk = C @ (Ad @ xhat_prev + beta_prev + BF @ Fhat_prev)
                d_rep[k] = True
            delta_dot = (dk - delta_prev) / Ts
            Fraw = H1 @ delta_prev + H2 @ delta_dot + G1 @ xhat_prev + G3 @ beta_prev
            Fhat = np.empty(2)
            for axis in range(2):
                Fhat[axis] = (Cf @ xf[axis])[0] + Df[0, 0] * Fraw[axis]
                xf[axis] = Af @ xf[axis] + Bf[:, 0] * Fraw[axis]
            Fx = Fraw if feedback == "raw" else Fhat
            innov_prev = delta_prev - C @ xhat_prev
            xhat = Ad @ xhat_prev + beta_prev + BF @ Fx + K @ innov_prev
            F_hat[k] = Fhat
            d_hat[k] = C @ xhat
            x_hat[k] = xhat
            xhat_prev, delta_prev, g_prev, Fhat_prev = xhat, dk, gk, Fhat

    def _run_kalman(self, delta, g, out):
        """Steady-state Kalman filter on xa = [x, F(, Fdot)]:

        innovation  nu = delta[k] - Ca xa[k|k-1]          (a missing delta[k] -> Ca xa[k|k-1])
        update      xa[k|k] = xa[k|k-1] + L nu
        output      Fhat[k] = F[k|k], xhat[k] = x[k|k], delta_hat = C x[k|k]
        predict     xa[k+1|k] = Aa xa[k|k] + Ba g[k]
        """
        G = self.gains
        L, Aa, Ba, Ca = (np.asarray(G[k]) for k in ("L", "Aa", "Ba", "Ca"))
        n = self.nx
        C = Ca[:, :n]
        N = delta.shape[0]
        F_hat, d_hat, x_hat, d_rep, g_held = (out[k] for k in ("F_hat", "delta_hat", "x_hat", "delta_replaced",
                                                                  "g_held"))
        g_last = np.zeros(4)
        xpred = np.zeros(Aa.shape[0])
        for k in range(N):
            gk, g_held[k] = _held_g(g[k], g_last)
            g_last = gk
            dk = delta[k]
            if not np.all(np.abs(dk) <= INPUT_LIMIT):  # NaN, inf or beyond the input bound
                dk = Ca @ xpred
                d_rep[k] = True
            nu = dk - Ca @ xpred
            xupd = xpred + L @ nu
            F_hat[k] = xupd[n:n + 2]
            x_hat[k] = xupd[:n]
            d_hat[k] = C @ xupd[:n]
            xpred = Aa @ xupd + Ba @ gk
