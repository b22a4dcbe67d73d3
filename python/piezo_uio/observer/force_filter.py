"""The force filter (paper Eq. 12 and higher orders) as a discrete SISO state space, one per axis."""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from piezo_uio.errors import DesignError

__all__ = ["FILTER_KINDS", "force_filter"]

FILTER_KINDS = ("lowpass", "ramp")


def _filter_chain(order, kind):
    """Output weights c of the chain x_i = (1 + tau s)^-i Fraw, i = 1..order."""
    c = np.zeros(order)
    if kind == "lowpass":  # (1 + tau s)^-N: critically damped, -20 N dB/decade
        c[-1] = 1.0
    elif kind == "ramp":  # (1 + N tau s) / (1 + tau s)^N: DC gain 1 and no ramp lag (H'(0) = 0)
        if order < 2:
            raise DesignError("filter_kind 'ramp' needs filter_order >= 2")
        c[-2] = order
        c[-1] = -(order - 1)
    else:
        raise DesignError(f"filter_kind must be one of {FILTER_KINDS}, got {kind!r}")
    return c


def _filter_mag(x, c):
    """|H(j w)| of the chain filter at normalised frequency x = w tau."""
    p = 1.0 / (1.0 + 1j * np.asarray(x, float))
    return np.abs(sum(ci * p ** (i + 1) for i, ci in enumerate(c)))


def _filter_x3db(c):
    """Normalised -3 dB frequency w tau of the chain filter (|H| crosses 1/sqrt(2) going down)."""
    target = 1.0 / math.sqrt(2.0)
    xs = np.logspace(-6, 6, 2401)
    m = _filter_mag(xs, c)
    idx = np.nonzero(m < target)[0]
    i = int(idx[0])
    lo, hi = xs[i - 1], xs[i]
    for _ in range(80):  # ratio hi/lo from 1.0116 to 1 + 1e-16
        mid = math.sqrt(lo * hi)
        if _filter_mag(mid, c) < target:
            hi = mid
        else:
            lo = mid
    return math.sqrt(lo * hi)


def force_filter(Ts, order=1, kind="lowpass", bandwidth=None, tau=None) -> dict:
    """The force filter as a discrete SISO state space (applied to each axis).

    Continuous prototype (Eq. 12 for order 1): chain x_i' = (x_{i-1} - x_i) / tau, x_0 = Fraw,
    output c . x (``kind="lowpass"``: 1/(1+tau s)^N; ``"ramp"``: (1+N tau s)/(1+tau s)^N).
    Discretised exactly (ZOH, Fraw held over a sample) and read one sample ahead, so that the filter
    has direct feed-through and adds no delay of its own::

        xf[k+1] = Af xf[k] + Bf r[k],   Fhat[k] = Cf xf[k] + Df r[k],   r[k] = Fraw[k-1]

    with Af = Phi, Bf = Gamma, Cf = c Phi, Df = c Gamma; ``Chold = c`` gives the previous output
    Fhat[k-1] = c xf[k] (used to predict a missing sample). tau from ``tau`` or from the -3 dB
    ``bandwidth`` [Hz].
    """
    order = int(order)
    if order < 1 or order > 8:
        raise DesignError(f"filter_order must be 1..8, got {order}")
    c = _filter_chain(order, kind)
    x3 = _filter_x3db(c)
    if tau is None:
        if bandwidth is None or not (bandwidth > 0 and math.isfinite(bandwidth)):
            raise DesignError(f"bandwidth must be a positive number of Hz, got {bandwidth!r}")
        if bandwidth >= 0.5 / Ts:
            raise DesignError(f"bandwidth {bandwidth:g} Hz is not below the Nyquist frequency {0.5 / Ts:g} Hz "
                              f"of Ts = {Ts:g} s")
        tau = x3 / (2 * math.pi * bandwidth)
    tau = float(tau)
    if not (tau > 0 and math.isfinite(tau)):
        raise DesignError(f"tau_f must be a positive number of seconds, got {tau!r}")
    A = (np.eye(order, k=-1) - np.eye(order)) / tau
    b = np.zeros((order, 1))
    b[0, 0] = 1.0 / tau
    Mx = np.zeros((order + 1, order + 1))
    Mx[:order, :order] = A * Ts
    Mx[:order, order:] = b * Ts
    eM = scipy.linalg.expm(Mx)
    Phi, Gam = eM[:order, :order], eM[:order, order:]
    # shape of the prototype, for the report: peak gain and overshoot of the step response
    # (c . x(t) for a unit step; the ramp kind trades an overshoot for no ramp lag)
    xs = np.logspace(-3, 3, 601)
    Mh = np.zeros((order + 1, order + 1))
    Mh[:order, :order] = A * (tau / 100.0)
    Mh[:order, order:] = b * (tau / 100.0)
    eh = scipy.linalg.expm(Mh)  # exact step of tau / 100, iterated over 30 tau
    xh, step = np.zeros(order), np.empty(3000)
    for i in range(3000):
        xh = eh[:order, :order] @ xh + eh[:order, order]
        step[i] = c @ xh
    return {
        "peak_gain": float(np.max(_filter_mag(xs, c))),
        "step_overshoot": float(max(np.max(step) - 1.0, 0.0)),
        "order": order,
        "kind": kind,
        "tau": tau,
        "bandwidth_hz": x3 / (2 * math.pi * tau),
        "Af": Phi,
        "Bf": Gam,
        "Cf": (c @ Phi)[None, :],
        "Df": (c @ Gam)[None, :],
        "Chold": c[None, :],
    }
