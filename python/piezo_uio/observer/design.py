"""Observer design: the paper's inverse-dynamics UIO, the open-loop inverse and a Kalman filter.

Everything is designed in discrete time on the exact ZOH plant of ``realization.discretize``::

    x[k+1] = Ad x[k] + Bw g[k] + BF F[k],      delta[k] = C x[k] (+ sensor noise)

and produces the one runtime form of docs/ARCHITECTURE.md ("Observer runtime") (:class:`Observer`,
:mod:`piezo_uio.observer.file`)::

    u[k] = [y[k], z[k], g(4)],   out[k] = Co w[k] + Do u[k] = [Fy_hat, Fz_hat, y_hat, z_hat, x_hat (n)]
    w[k+1] = Ao w[k] + Bo u[k],   delta_pred[k] = Cp w[k] + Dp g[k]   (replaces a non-finite delta[k])

Methods (docs/observer_design_notes.md has the derivations and the figures reached):

``"uio"`` -- native discrete-time inverse-dynamics UIO (Liu & Peng; paper Eq. 9-12).
    With M = (C BF)^-1 (2x2; relative degree one), the force that moved the state from k-1 to k is
    ``F[k-1] = M (delta[k] - C Ad x[k-1] - C Bw g[k-1])``. The observer::

        Fraw[k-1] = H1 delta[k-1] + H2 delta'[k] + G1 xhat[k-1] + G2 xhat'[k] + G3 beta[k-1]   (Eq. 11)
        xhat[k]   = Ad xhat[k-1] + beta[k-1] + BF Fraw[k-1] + K (delta[k-1] - C xhat[k-1])  (Eq. 9)
        Fhat[k]   = filter(Fraw)[k]                                                          (Eq. 12)

    with ``delta'[k] = (delta[k] - delta[k-1]) / Ts`` (backward difference), ``beta[k-1] = Bw g[k-1]``
    and the gains ``H1 = M, H2 = Ts M, G1 = -M C Ad, G2 = 0, G3 = -M C``. The error
    ``e = x - xhat`` obeys ``e[k] = (P Ad - K C) e[k-1]`` (P = I - BF M C): n - 2 eigenvalues are the
    invariant zeros of (Ad, BF, C) whatever K is, and ``C (P Ad - K C) = -C K C`` shows that the other
    two are the eigenvalues of ``-C K``; K (minimum norm) places them at ``poles``.
    The estimate carries a one-sample delay by construction: delta[k] is the first sample that
    depends on F[k-1], so Fhat[k] estimates F[k-1] (50 us at the paper's Ts).
    Note: after every step C xhat[k] = delta[k], so the innovation delta[k-1] - C xhat[k-1] is
    identically zero and K never acts (the two modes it places are never excited): the estimates
    equal those of the open-loop inverse. That is forced: a square invertible force path has one
    left inverse, z^-1 Gp_F(z)^-1, whose poles are the invariant zeros. Default poles (0, 0), K = 0.
    ``feedback="filtered"`` is the literal reading of Eq. 9 + 12 (the state observer driven by the
    filtered force); there K matters and the loop may be unstable (checked, refused).

``"inverse"`` -- the open-loop inverse-dynamics estimator (the paper's ref. 13): the model simulated
    open loop with the known input plus the inverse of the force path; algebraically the UIO with
    K = 0, with the same force filter.

``"kalman"`` -- steady-state Kalman filter on the state augmented with the force modelled as a random
    walk (``force_model="random_walk"``) or integrated random walk (F, Fdot; default), measurement
    noise ``noise_rms``, process noise ``q_state`` on x and, per axis, on the last force state, set so
    that each axis' -3 dB force bandwidth is the requested one (secant iteration).

Every design is checked (C BF full rank, stability of the complete observer; strong detectability,
i.e. every invariant zero of the sampled force path (Ad, BF, C) inside the unit circle, for "uio" and
"inverse" only: a Kalman filter needs only the detectability of the augmented pair and a stabilising
Riccati solution, which are checked for "kalman"; :mod:`piezo_uio.observer.structure`) and carries a report
(:mod:`piezo_uio.observer.figures`; text: :func:`piezo_uio.observer.report.format_design_report`). A refusal names
what works on the model (:mod:`piezo_uio.observer.advice`): another method (tried) or the identify options
of the model's own identification report that give an invertible model. The force filter is
:mod:`piezo_uio.observer.force_filter`, the compositions of the runtime form :mod:`piezo_uio.observer.methods`.
"""

from __future__ import annotations

import math
import os

import numpy as np

from piezo_uio.errors import DesignError
from piezo_uio.model.loader import load_model
from piezo_uio.model.model import Model
from piezo_uio.model.realization import discretize
from piezo_uio.observer.advice import kalman_alternative, what_works
from piezo_uio.observer.figures import design_report, pole_rows
from piezo_uio.observer.file import METHODS, Observer
from piezo_uio.observer.force_filter import force_filter
from piezo_uio.observer.methods import (
    compose_inverse,
    kalman_augmented,
    kalman_filter,
    place_lambda,
    tune_kalman,
)
from piezo_uio.observer.structure import (
    check_cbf,
    check_detectable,
    check_zeros,
    continuous_zero_check,
    describe_z,
    invariant_zeros,
    outside_zeros,
)

__all__ = ["METHODS", "DEFAULTS", "Observer", "design_observer", "invariant_zeros"]

#: Default tuning per method (chosen to meet :data:`piezo_uio.sim.scenarios.TARGETS` on the paper model
#: with 5 nm RMS noise, see docs/observer_design_notes.md).
DEFAULTS = {
    "uio": {"bandwidth": 40.0, "filter_order": 3, "filter_kind": "ramp", "poles": (0.0, 0.0)},
    "inverse": {"bandwidth": 40.0, "filter_order": 3, "filter_kind": "ramp"},
    "kalman": {"bandwidth": 25.0, "force_model": "integrated_random_walk", "q_state": 1e-6},
}


def design_observer(model, method="auto", bandwidth=None, noise_rms=0.005, filter_order=None,
                    tau_f=None, poles=None, filter_kind=None, force_model=None, q_state=None,
                    feedback="raw", allow_unstable=False) -> Observer:
    """Design an observer for ``model`` (a :class:`~piezo_uio.model.model.Model`, a model file or "paper").

    method: "uio" | "inverse" | "kalman" (module doc), or "auto": "uio" when the model is strongly
        detectable, else "kalman" (report["method_choice"] says which and why).
    bandwidth [Hz]: force bandwidth (the force filter's -3 dB frequency for "uio"/"inverse", the
        Kalman force process noise for "kalman"); default ``DEFAULTS[method]``.
    noise_rms [um]: displacement sensor noise (Kalman R; reported force noise).
    filter_order, filter_kind: force filter (1 = Eq. 12; "lowpass" (1+tau s)^-N, "ramp"
        (1+N tau s)/(1+tau s)^N, no ramp lag; order 1 is always "lowpass").
    tau_f [s]: the filter time constant given literally (overrides bandwidth; the paper uses Ts);
        without filter_order it means the paper's first-order filter (Eq. 12).
        For "kalman", tau_f sets the bandwidth 1 / (2 pi tau_f).
    poles: the two output-injection error poles of "uio" (z-plane; default (0, 0): K = 0; with the
        default raw feedback K does not change the estimates, see the module doc).
    force_model: "random_walk" | "integrated_random_walk" (Kalman; default the latter).
    q_state: Kalman process noise on the plant state, as a variance per sample [um^2]
        (model uncertainty; default 1e-6).
    feedback: "raw" (default: the state observer uses the unfiltered inverse-dynamics force) or
        "filtered" (the literal Eq. 9 + 12 loop), for "uio" / "inverse".
    allow_unstable: return (with report["stable"] False) instead of raising when the complete
        observer is unstable.
    """
    if method not in METHODS + ("auto",):
        raise DesignError(f"method must be one of {METHODS + ('auto',)}, got {method!r}")
    if isinstance(model, (str, os.PathLike)):
        model = load_model(model)
    if not isinstance(model, Model):
        raise DesignError(f"design_observer(model): expected a piezo_uio.model.model.Model or a model file, "
                          f"got {type(model).__name__}")
    if not (noise_rms is not None and noise_rms > 0 and math.isfinite(noise_rms)):
        raise DesignError(f"noise_rms must be a positive number of um, got {noise_rms!r}")
    defaults = DEFAULTS.get(method)
    plant = discretize(model)
    n = plant.n
    M, cbf_cond = check_cbf(plant)
    zeros = invariant_zeros(plant.Ad, plant.BF, plant.C)
    outside = outside_zeros(zeros)
    auto_note = None
    if method == "auto":  # the paper's UIO where it can work, else the Kalman filter (which needs less)
        method = "kalman" if outside else "uio"
        auto_note = ("method auto -> " + method + (": the model is strongly detectable" if not outside else
                     ": the model is not strongly detectable (max |invariant zero| "
                     f"{abs(outside[0]):.4f}), the inverse-dynamics methods cannot be used"))
        defaults = DEFAULTS[method]
    if method in ("uio", "inverse") and outside:
        # strong detectability is needed by the inverse-dynamics methods only; the refusal names what works
        check_zeros(zeros, plant.Ts, method, what_works(model, noise_rms, method, design_observer))
    extra = {"method": method, "strongly_detectable": not outside}
    if auto_note:
        extra["method_choice"] = auto_note
    if outside:
        extra["note"] = ("not strongly detectable (invariant zero(s) " + ", ".join(
            describe_z(z, plant.Ts) for z in outside) + "): the inverse-dynamics methods cannot be used; "
            "the Kalman filter needs only the detectability of the augmented pair, checked")
    if method in ("uio", "inverse"):
        if filter_order is None:  # a literal tau_f means the paper's first-order Eq. 12
            order = 1 if tau_f is not None else defaults["filter_order"]
        else:
            order = int(filter_order)
        if filter_kind is None:
            kind = defaults["filter_kind"] if order >= 2 else "lowpass"
        else:
            kind = filter_kind
        bw = defaults["bandwidth"] if (bandwidth is None and tau_f is None) else bandwidth
        filt = force_filter(plant.Ts, order=order, kind=kind, bandwidth=bw, tau=tau_f)
        if method == "uio":
            lam = place_lambda(defaults["poles"] if poles is None else poles)
            K = -np.linalg.pinv(plant.C) @ lam  # -C K = lam (minimum-norm K)
        else:
            if poles is not None:
                raise DesignError("poles: the open-loop inverse has no output injection (K = 0)")
            K = np.zeros((n, 2))
        if feedback not in ("raw", "filtered"):
            raise DesignError(f"feedback must be 'raw' or 'filtered', got {feedback!r}")
        Ao, Bo, Co, Do, Cp, Dp, M = compose_inverse(plant, K, filt, feedback)
        gains = {
            "K": K, "H1": M, "H2": plant.Ts * M, "G1": -M @ plant.C @ plant.Ad,
            "G2": np.zeros((2, n)), "G3": -M @ plant.C, "M": M, "feedback": feedback,
            "Ad": plant.Ad, "Bw": plant.Bw, "BF": plant.BF, "C": plant.C,
            "filter": {k: filt[k] for k in ("order", "kind", "tau", "bandwidth_hz", "peak_gain",
                                             "step_overshoot", "Af", "Bf", "Cf", "Df", "Chold")},
            "definitions": "delta'[k] = (delta[k] - delta[k-1]) / Ts; beta[k-1] = Bw g[k-1]; "
                           "Fraw[k-1] = H1 delta[k-1] + H2 delta'[k] + G1 xhat[k-1] + G3 beta[k-1]; "
                           "xhat[k] = Ad xhat[k-1] + beta[k-1] + BF Fx + K (delta[k-1] - C xhat[k-1]) with "
                           "Fx = Fraw[k-1] (feedback 'raw') or Fhat[k] (feedback 'filtered'); "
                           "filter: xf[k+1] = Af xf[k] + Bf Fraw[k-1], Fhat[k] = Cf xf[k] + Df Fraw[k-1] (per axis)",
        }
        extra["filter"] = (f"order {order} {kind}, tau_f = {filt['tau']:.6g} s "
                           f"({filt['tau'] / plant.Ts:.4g} Ts), -3 dB at {filt['bandwidth_hz']:.4g} Hz, "
                           f"peak gain {filt['peak_gain']:.3f}, step overshoot {100 * filt['step_overshoot']:.1f} %")
        extra["structure"] = ("native discrete-time inverse dynamics, Fraw[k-1] from delta[k] "
                              "(one-sample delay), " + ("filter on the output" if feedback == "raw" else
                              "filtered force fed back into the state observer (literal Eq. 9 + 12)"))
        extra["feedback"] = feedback
        if method == "uio":
            extra["injection_poles"] = pole_rows(np.linalg.eigvals(lam), plant.Ts)
    else:
        fm = defaults["force_model"] if force_model is None else force_model
        Aa, Ba, Ca = kalman_augmented(plant, fm)
        try:
            check_detectable(Aa, Ca)
        except DesignError as exc:
            raise DesignError(f"{exc}{kalman_alternative(model, noise_rms, outside, design_observer)}") from None
        R = noise_rms ** 2 * np.eye(2)
        qx = defaults["q_state"] if q_state is None else float(q_state)
        if not (qx >= 0 and math.isfinite(qx)):
            raise DesignError(f"q_state must be a non-negative variance [um^2], got {q_state!r}")
        bw_req = defaults["bandwidth"] if bandwidth is None else bandwidth
        if tau_f is not None:
            bw_req = 1.0 / (2 * math.pi * tau_f)
        if not (isinstance(bw_req, (int, float)) and math.isfinite(bw_req) and 0 < bw_req < 0.5 / plant.Ts):
            raise DesignError(f"bandwidth must be a positive number of Hz below the Nyquist frequency "
                              f"{0.5 / plant.Ts:g} Hz, got {bw_req!r}")

        augmented = (Aa, Ba, Ca)
        try:
            q = tune_kalman(plant, augmented, qx, R, bw_req)
        except DesignError as exc:
            raise DesignError(f"{exc}{kalman_alternative(model, noise_rms, outside, design_observer)}") from None
        L, Q, (Ao, Bo, Co, Do, Cp, Dp) = kalman_filter(plant, augmented, qx, q, R)
        gains = {"L": L, "Aa": Aa, "Ba": Ba, "Ca": Ca, "Q": Q, "R": R, "force_model": fm,
                 "q_force": np.asarray(q), "q_state": qx, "M": M,
                 "definitions": "xa = [x, F] (random walk) or [x, F, Fdot]; w = xa[k|k-1]; "
                                "xa[k|k] = w + L (delta[k] - Ca w); xa[k+1|k] = Aa xa[k|k] + Ba g[k]; "
                                "Fhat[k] = F[k|k]"}
        extra["force_model"] = fm
        extra["structure"] = (f"steady-state Kalman filter, force {fm}, q_F = {q[0]:.4g}, {q[1]:.4g} per sample, "
                              f"R = ({noise_rms:g} um)^2 I, q_x = {qx:g}")
        extra["requested_bandwidth_hz"] = bw_req
    extra["cbf"] = (plant.C @ plant.BF).tolist()
    extra["invariant_zeros_continuous_check"] = continuous_zero_check(model, zeros, plant.Ts)
    rep = design_report((Ao, Bo, Co, Do), plant, zeros, cbf_cond, noise_rms, extra)
    if not rep["stable"] and not allow_unstable:
        raise DesignError(
            f"the complete discrete-time observer ({method}, state + filter, {Ao.shape[0]} states) is "
            f"unstable: spectral radius {rep['spectral_radius']:.6g} >= 1; pass allow_unstable=True "
            "to obtain it anyway for a report"
        )
    return Observer(method=method, Ts=plant.Ts, nx=n, Ao=Ao, Bo=Bo, Co=Co, Do=Do, Cp=Cp, Dp=Dp,
                    gains=gains, report=rep, model=model)
