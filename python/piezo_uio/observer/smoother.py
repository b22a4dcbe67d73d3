"""The smoother's model (``piezo-uio estimate --smooth``, :mod:`piezo_uio.pipeline.smooth`): the Kalman model
of an observer, its steady-state covariance, and the forward and backward runtimes of the fixed-interval
Rauch-Tung-Striebel smoother in the runtime form, so that both passes run on the compiled runtime.

The model is the one of the ``kalman`` method (:mod:`piezo_uio.observer.design`): the plant state
augmented with the force as an integrated random walk (x, F, dF/dt), its steady-state predicted
covariance P (discrete Riccati equation) and the Kalman gain L. The forward runtime is the Kalman
predictor (outputs the filtered force, the predicted state xp[k] and the innovation nu[k]); the backward
runtime, in reversed time, the Bryson-Frazier recursion lambda[k] = Ca^T S^-1 nu[k] + (Aa (I - L Ca))^T
lambda[k+1] with output P lambda[k] (the pipeline module has the equations).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from piezo_uio.errors import DesignError
from piezo_uio.model.model import Model
from piezo_uio.observer.design import design_observer
from piezo_uio.observer.file import RUNTIME_INPUTS, Observer

__all__ = ["SmootherModel"]


class SmootherModel:
    """The Kalman model of an observer (its own when it is a ``kalman`` observer, else a Kalman design
    on its model with the defaults and its noise), its steady-state covariance and the forward and
    backward runtimes of the smoother (module doc)."""

    def __init__(self, observer: Observer, model: Model | None = None):
        if model is None:
            model = observer.model
        self.model = model
        kal = observer
        if observer.method != "kalman":
            noise = observer.report.get("noise_rms_um") if isinstance(observer.report, dict) else None
            try:
                kal = design_observer(model, method="kalman", noise_rms=float(noise or 0.005))
            except DesignError as exc:
                raise DesignError(f"estimate --smooth: the smoother runs on the Kalman model and it cannot be "
                                  f"designed on this model: {exc}") from None
        g = kal.gains
        Aa, Ba, Ca, Q, R, L = (np.asarray(g[k], float) for k in ("Aa", "Ba", "Ca", "Q", "R", "L"))
        na = Aa.shape[0]
        n = kal.nx
        try:
            P = scipy.linalg.solve_discrete_are(Aa.T, Ca.T, Q, R)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise DesignError(f"estimate --smooth: no stabilising Riccati solution ({exc})") from None
        S = Ca @ P @ Ca.T + R
        At = Aa @ (np.eye(na) - L @ Ca)
        self.P, self.S = P, S
        self.Aa, self.Ba, self.Ca, self.L, self.na, self.n = Aa, Ba, Ca, L, na, n
        self.force_index = slice(n, n + 2)
        self.C = Ca[:, :n]
        self.kalman = kal
        self.noise_rms = float(kal.report.get("noise_rms_um", 0.005))
        Sd = np.hstack([np.eye(2), np.zeros((2, 4))])
        # forward runtime: the Kalman predictor w = xp[k] (the kalman observer's own Ao, Bo), outputs
        # [F(2), delta_hat(2) of the filter, xp (na), nu (2)]  (nx = na + 2 - 0: 4 + na + 2 rows)
        IL = np.eye(na) - L @ Ca
        Co = np.vstack([IL[n:n + 2], Ca[:, :n] @ IL[:n], np.eye(na), -Ca])
        Do = np.vstack([(L @ Sd)[n:n + 2], Ca[:, :n] @ (L @ Sd)[:n], np.zeros((na, RUNTIME_INPUTS)), Sd])
        self.forward = Observer(method="kalman", Ts=kal.Ts, nx=na + 2, Ao=kal.Ao, Bo=kal.Bo, Co=Co, Do=Do,
                                Cp=kal.Cp, Dp=kal.Dp, gains={}, report={}, model=kal.model)
        # backward runtime, in reversed time j = N-1-k: w[j] = lambda[k+1], input u = [nu[k], 0 (4)],
        # out[j] = P lambda[k] (the first 4 + (na - 4) = na rows)
        Bl = Ca.T @ np.linalg.inv(S)
        Ab = At.T
        Bb = np.hstack([Bl, np.zeros((na, 4))])
        self.backward = Observer(method="kalman", Ts=kal.Ts, nx=na - 4, Ao=Ab, Bo=Bb, Co=P @ Ab, Do=P @ Bb,
                                 Cp=np.zeros((2, na)), Dp=np.zeros((2, 4)), gains={}, report={}, model=kal.model)

    @property
    def Ts(self) -> float:
        return self.kalman.Ts
