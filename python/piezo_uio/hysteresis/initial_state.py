"""The memory state a log starts in, which the log itself does not contain.

A piezo stack is never demagnetised at the start of a log: it sits where the last experiment left it
(remanent polarisation). The hysteresis fit describes that unknown state by one number, an **earlier
excursion** v [V]: the state every operator of docs/hysteresis.md reaches from its demagnetised state
after the input 0 -> v -> u[0] (two ramps of :data:`EXCURSION_SAMPLES` samples; the operators are
rate-independent, so only the turning point v counts), with its creep modes settled on the output
there (the actuator rested long enough for the creep to end) and the dynamics D at rest. v = 0 is the
demagnetised start; the output at rest after the excursion is the remanent displacement. The state
decides how the next excursions behave (their branches start from it), not only the level at rest.

:func:`start_operator` is the reference (the numpy operators of :mod:`piezo_uio.hysteresis`);
:func:`core_operator` is the same operator compiled (``piezo_uio._core.HysteresisTransfer``, the C++
operator of the runtime), which :func:`gamma_from` and :func:`gamma_rows` run: the same numbers to
rounding (python_tests/test_fit_scoring.py), at the cost of one pass in C++.
"""

from __future__ import annotations

import math

import numpy as np

from piezo_uio.errors import ModelError
from piezo_uio.hysteresis.base import lfilter
from piezo_uio.hysteresis.front_end import build_operator
from piezo_uio.model.hysteresis_params import check_params, hysteresis_to_dict

__all__ = ["EXCURSION_SAMPLES", "excursion", "settle_samples", "start_operator", "core_operator", "gamma_from",
           "gamma_rows", "at_rest_filter"]

EXCURSION_SAMPLES = 64  #: samples of each ramp of the earlier excursion (its speed does not matter)
_SETTLE_TOL = 1e-7  #: the dynamics' transient left after the excursion's hold, relative
_SETTLE_CAP = 400_000  #: at most this many samples of hold


def excursion(u0: float, v: float) -> np.ndarray:
    """The input 0 -> v -> u0 (two linear ramps) that leads an operator from its demagnetised state to
    the state of an earlier excursion to v."""
    n = EXCURSION_SAMPLES
    return np.r_[np.linspace(0.0, float(v), n), np.linspace(float(v), float(u0), n)]


def settle_samples(a) -> int:
    """Samples of hold after which the transient of the discrete filter with denominator ``a`` has
    decayed to :data:`_SETTLE_TOL` (0 for a static filter)."""
    a = np.atleast_1d(np.asarray(a, float))
    if a.size <= 1:
        return 0
    rho = float(np.max(np.abs(np.roots(a))))
    if not rho < 1.0:
        return _SETTLE_CAP
    if rho == 0.0:
        return a.size
    return int(min(_SETTLE_CAP, math.ceil(math.log(_SETTLE_TOL) / math.log(rho)) + a.size))


def start_operator(params, sample_time: float, v: float, u0: float):
    """A fresh operator of ``params`` in the state of an earlier excursion to ``v`` ending at ``u0``,
    creep modes (if any) settled on the hysteresis output there."""
    op = build_operator(params, sample_time)
    if float(v) == 0.0 and float(u0) == 0.0:  # no excursion: the demagnetised state as built (no input)
        return op
    ex = excursion(u0, v)
    if hasattr(op, "inner"):  # creep: the modes at their fixed point h (a long rest)
        h = op.inner.run(ex)
        op.z[:] = h[-1]
    else:
        op.run(ex)
    return op


def core_operator(params, sample_time: float | None, v: float, u0: float):
    """The compiled operator (``piezo_uio._core.HysteresisTransfer``) of ``params`` in the state of
    :func:`start_operator` (the excursion 0 -> v -> u0 run, creep modes settled on its output):
    ``run(u)``, ``run_rows(u, b, a, rows)``, ``creep_state``."""
    from piezo_uio import _core

    check_params(params, "<operator>", "hysteresis")
    if params.creep is not None and sample_time is None:
        raise ModelError("<operator>: creep needs the model's sample time")
    op = _core.HysteresisTransfer(hysteresis_to_dict(params), 1.0 if sample_time is None else float(sample_time))
    if not (float(v) == 0.0 and float(u0) == 0.0):  # (else the demagnetised state as built)
        op.start(excursion(u0, v))
    return op


def gamma_from(params, sample_time: float, u, v: float) -> np.ndarray:
    """Gamma(u) (N,) from the state of an earlier excursion to ``v`` (ending at u[0])."""
    u = np.asarray(u, float)
    if u.size == 0:
        return np.zeros(0)
    return core_operator(params, sample_time, v, float(u[0])).run(u)


def gamma_rows(params, sample_time: float, u, v: float, dyn, rows) -> np.ndarray:
    """D[Gamma(u)] at the increasing sample indices ``rows``, Gamma from the state of an earlier
    excursion to ``v``, D = (b, a) for lfilter at rest on its first sample (:func:`at_rest_filter`) or
    None (D = 1): ``at_rest_filter(*dyn)(gamma_from(params, sample_time, u, v))[rows]`` in one compiled
    pass (the full-rate output is not stored)."""
    u = np.asarray(u, float)
    rows = np.asarray(rows, np.int64)
    if u.size == 0:
        return np.zeros(rows.size)
    op = core_operator(params, sample_time, v, float(u[0]))
    if dyn is None:
        return op.run(u)[rows]
    return op.run_rows(u, np.asarray(dyn[0], float), np.asarray(dyn[1], float), rows)


def at_rest_filter(b, a):
    """x -> D[x] with D (unit DC gain, lfilter's b / a) at rest on x[0] before the first sample: the
    dynamics of an actuator that sat at its initial state (identity when b / a is None)."""
    if b is None:
        return lambda x: np.asarray(x, float)

    def filt(x):
        x = np.asarray(x, float)
        if x.size == 0:
            return x
        return x[0] + lfilter(b, a, x - x[0])

    return filt
