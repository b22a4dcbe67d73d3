"""The runtime form of an observer run by a plain numpy loop, from the Gamma outputs g (not from U).

``w[k+1] = Ao w[k] + Bo u[k]``, ``out[k] = Co w[k] + Do u[k]`` with ``u[k] = [delta[k], g[k]]``: the
update that the compiled runtime (:class:`piezo_uio.runtime.plant.Estimator`) runs after its front end.
Compared with :class:`piezo_uio.reference.observer.ReferenceObserver` (the equations of each method) it
checks the composition of the runtime matrices; compared with the compiled runtime, the C++ update.
"""

from __future__ import annotations

import numpy as np

from piezo_uio.limits import INPUT_LIMIT
from piezo_uio.observer.file import Observer

__all__ = ["run_runtime_form", "settle_runtime_form"]


def settle_runtime_form(observer: Observer, g_rest, delta_rest, n: int) -> np.ndarray:
    """The observer state after ``n`` samples at rest from w = 0: ``w <- Ao w + Bo [delta_rest; g_rest]``
    (the settling of a start at rest: ``Observer::start_at_rest``)."""
    u = np.r_[np.asarray(delta_rest, float).reshape(2), np.asarray(g_rest, float).reshape(4)]
    bu = observer.Bo @ u
    w = np.zeros(observer.nw)
    for _ in range(int(n)):
        w = observer.Ao @ w + bu
    return w


def run_runtime_form(observer: Observer, delta, g, w0=None) -> dict:
    """Run the runtime form ``w[k+1] = Ao w + Bo u``, ``out = Co w + Do u`` over (N, 2), (N, 4), from
    ``w0`` (nw,) (default 0).

    A non-finite delta[k] (any component, or one beyond ``limits.INPUT_LIMIT``) is replaced by
    ``Cp w[k] + Dp g[k]``; a non-finite g[k]
    (any component) by the last finite g (zeros before the first), and that held g is what the
    prediction uses. Returns F_hat (N, 2), delta_hat (N, 2), x_hat (N, nx), delta_replaced (N,),
    g_held (N,) and u (N, 6), the inputs actually used.
    """
    delta = np.array(delta, dtype=float)
    g = np.array(g, dtype=float)
    N = delta.shape[0]
    if delta.shape != (N, 2) or g.shape != (N, 4):
        raise ValueError(f"delta must be (N, 2) and g (N, 4); got {delta.shape}, {g.shape}")
    g_held = ~np.all(np.isfinite(g), axis=1)
    if np.any(g_held):
        last = np.zeros(4)
        for k in range(N):
            if g_held[k]:
                g[k] = last
            else:
                last = g[k]
    with np.errstate(invalid="ignore"):  # (NaN compared)
        d_rep = ~np.all(np.abs(delta) <= INPUT_LIMIT, axis=1)  # beyond the input bound: as NaN (C++ step)
    Ao, Bo, Co, Do, Cp, Dp = (observer.Ao, observer.Bo, observer.Co, observer.Do, observer.Cp, observer.Dp)
    u = np.hstack([np.where(d_rep[:, None], 0.0, delta), g])
    BoU = u @ Bo.T
    Bd = Bo[:, :2]
    W = np.empty((N, observer.nw))
    w = np.zeros(observer.nw) if w0 is None else np.array(w0, dtype=float)
    for k in range(N):
        W[k] = w
        if d_rep[k]:
            dk = Cp @ w + Dp @ u[k, 2:]
            u[k, :2] = dk
            w = Ao @ w + BoU[k] + Bd @ dk
        else:
            w = Ao @ w + BoU[k]
    out = W @ Co.T + u @ Do.T
    return {"F_hat": out[:, :2], "delta_hat": out[:, 2:4], "x_hat": out[:, 4:],
            "delta_replaced": d_rep, "g_held": g_held, "u": u}
