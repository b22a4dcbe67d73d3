"""A classical Prandtl-Ishlinskii operator fitted to one input / output pair (public
``piezo_uio.fit_prandtl_ishlinskii``): :func:`piezo_uio.identification.hysteresis_fit.fit_hysteresis`
with the class ``pi`` alone, so that a script and ``identify`` fit a PI the same way.

y ~ offset + D[Gamma(u)]: n hysterons, thresholds r_k = A (k / n)^1.55 (k = 0..n-1, A the largest |u|),
weights of one sign (the sign of the least-squares gain of y on u; the cross transfers have a negative
static gain, written as a PI negative as a whole, see :mod:`piezo_uio.model.model`), the displacement
sensor's zero fitted and reported for a log that does not start at rest (not part of the operator),
and the log's initial memory state
fitted as an earlier excursion (:mod:`piezo_uio.hysteresis.initial_state`): a stack is never
demagnetised at the start of a log. An optional linear filter on the play columns (e.g. the dynamics D
with unit DC gain) fits y = D[Gamma(u)] + offset, still linear in the weights.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from piezo_uio import _core
from piezo_uio.errors import PiezoUIOError
from piezo_uio.hysteresis.initial_state import start_operator
from piezo_uio.identification.hysteresis_fit import DEFAULT_PI_SIZE, HysteresisFit, fit_hysteresis, pi_thresholds

__all__ = ["PIFit", "default_thresholds", "fit_prandtl_ishlinskii"]


def default_thresholds(u, n_hysterons: int = DEFAULT_PI_SIZE) -> np.ndarray:
    """r_k = A (k / n)^1.55, k = 0..n-1, A = max |u| (r_0 = 0 is the linear term; every play is exercised)."""
    a = float(np.max(np.abs(np.asarray(u, float))))
    if not (a > 0 and math.isfinite(a)):
        raise PiezoUIOError("fit_prandtl_ishlinskii: the input is zero (nothing to fit)")
    try:
        n = int(n_hysterons)
    except (TypeError, ValueError):
        raise PiezoUIOError(f"fit_prandtl_ishlinskii: n_hysterons must be an integer >= 1, got {n_hysterons!r}") from None
    if n < 1:
        raise PiezoUIOError(f"fit_prandtl_ishlinskii: n_hysterons must be >= 1, got {n_hysterons!r}")
    return pi_thresholds(a, n)


class PIFit(HysteresisFit):
    """Result of :func:`fit_prandtl_ishlinskii`: a :class:`HysteresisFit` of the class ``pi`` (weights
    all >= 0 or all <= 0; offset [um]; excursion [V] and remanent [um]: the fitted initial state; rms
    [um], range [um] and rms_pct over the excitation samples), plus the compiled operator."""

    @property
    def initial_state(self) -> np.ndarray:
        """The play states (n,) the log starts in (the state of the fitted earlier excursion)."""
        u0 = float(self.info["u0"])
        return start_operator(self.params, self.info["sample_time"], self.excursion, u0).state.copy()

    @property
    def operator(self):
        """A fresh ``piezo_uio.PrandtlIshlinskii`` (compiled core) with these thresholds and weights, in
        the fitted initial state (``reset()`` takes it to the demagnetised state)."""
        op = _core.PrandtlIshlinskii(np.asarray(self.thresholds, float), np.asarray(self.weights, float))
        op.set_state(self.initial_state)
        return op

    @property
    def n_samples(self) -> int:
        return int(self.info["fitted_samples"])


def fit_prandtl_ishlinskii(u, y, n_hysterons: int = DEFAULT_PI_SIZE, thresholds=None, sign="auto",
                           fit_offset="auto", mask=None,
                           filter: Callable[[np.ndarray], np.ndarray] | None = None,
                           sample_time: float | None = None, initial_state="estimate") -> PIFit:
    """Fit a classical PI y ~ offset + sum_k w_k play(u; r_k), from the log's fitted initial state.

    u, y (N,): input [V] and output [um]; ``mask`` (N,) bool: the samples that may enter the fit
    (default all; the rest before the excitation only decides the initial state). thresholds: default
    :func:`default_thresholds` (r_k = A (k / n)^1.55). sign: "auto" (the sign of the gain of y on u), +1
    (weights >= 0) or -1 (weights <= 0). fit_offset: "auto" (a constant only for a log that does not
    start at rest), True or False. filter: optional linear map of a
    whole signal applied to every play column (e.g. the dynamics D with unit DC gain: y = D[Gamma(u)] +
    offset). sample_time [s]: when given, the samples within 30 ms after a voltage step are left out of
    the fit, as ``identify`` does. initial_state: "estimate", "demagnetised" or an excursion [V]
    (see :func:`~piezo_uio.identification.hysteresis_fit.fit_hysteresis`, which this calls with the
    class ``pi`` alone).
    """
    if sign not in ("auto", 1, -1):
        raise PiezoUIOError(f"fit_prandtl_ishlinskii: sign must be 'auto', 1 or -1, got {sign!r}")
    u = np.asarray(u, dtype=float)
    r = default_thresholds(u, n_hysterons) if thresholds is None else np.asarray(thresholds, float)
    if r.ndim != 1 or r.size == 0 or np.any(r < 0) or np.any(np.diff(r) <= 0):
        raise PiezoUIOError("fit_prandtl_ishlinskii: thresholds must be >= 0 and strictly increasing")
    if filter is not None and not callable(filter):
        raise PiezoUIOError("fit_prandtl_ishlinskii: filter must be a callable of a whole signal")
    fit = fit_hysteresis(u, y, 1.0 if sample_time is None else sample_time, classes=("pi",), dynamics=filter,
                         sizes={"pi": (r.size,)}, thresholds=r, fit_offset=fit_offset, mask=mask,
                         sign=None if sign == "auto" else sign, initial_state=initial_state,
                         where="fit_prandtl_ishlinskii")
    if np.all(fit.params.weights == 0):
        raise PiezoUIOError("fit_prandtl_ishlinskii: all weights are zero (no response to u)")
    out = PIFit(**{k: getattr(fit, k) for k in HysteresisFit.__dataclass_fields__})
    out.info = {**fit.info, "u0": float(u[0]), "filtered": filter is not None,
                "fitted_samples": int(fit.info.get("fitted_samples", 0))}
    return out
