"""The compiled plant and observer runtime, wrapped for numpy use.

``Plant(model)`` runs the 2-DoF plant of Eq. 1 in C++ (exact zero-order hold of the well-conditioned
realisation of :mod:`piezo_uio.model.realization`); ``Estimator(observer)`` runs a designed observer
(:mod:`piezo_uio.observer.design`, :class:`piezo_uio.observer.file.Observer`) in C++. Both pick the fixed-size instantiation that firmware uses (12 model
states, 15 hysterons per PI, 20 observer states) when the model fits in it, and a dynamic-size one
otherwise; ``scalar="float"`` selects the single-precision build (fixed sizes only).

A model whose hysteresis is not a classical PI on every transfer (model file version 2: ``api``,
``preisach``, ``everett``, ``creep``; docs/hysteresis.md) runs on the general front end
(:mod:`piezo_uio.runtime.front_end`): ``_core.PlantGeneral`` / ``_core.ObserverGeneral`` (double, any sizes) or
the fixed-size float build (15 hysterons, 32 preisach or everett cells, 4 creep modes, paper sizes). ``front_end=`` (a ``hysteresis`` section
in that format, already DC-normalised) overrides the model's own.

Arrays: U (N, 2) [V], F (N, 2) [mN], delta (N, 2) [um]; every batch call keeps the state, so a long log
can be processed chunk by chunk.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from piezo_uio import _core
from piezo_uio.errors import ModelError, PiezoUIOError
from piezo_uio.limits import INPUT_LIMIT
from piezo_uio.model.conventions import TRANSFERS
from piezo_uio.model.model import Model
from piezo_uio.model.realization import discretize
from piezo_uio.runtime.front_end import (
    core_transfers,
    front_end_cells,
    front_end_sizes,
    front_end_spec,
    is_classical_pi,
    model_front_end,
)

__all__ = ["Plant", "Estimator", "EstimateChunk", "STATUS_VOLTAGE_HELD", "STATUS_MEASUREMENT_PREDICTED",
           "STATUS_FORCE_HELD"]

STATUS_VOLTAGE_HELD = 1  #: U[k] was not finite: the last finite U was used
STATUS_MEASUREMENT_PREDICTED = 2  #: (estimator) delta[k] was not finite: the observer's prediction was used
STATUS_FORCE_HELD = 4  #: (plant) F[k] was not finite: the last finite F was used


def _general_fits(spec: dict) -> bool:
    nh, npc, nc = front_end_sizes(spec)
    npre, nev = front_end_cells(spec)
    return (nh <= _core.PAPER_HYSTERONS and npre <= _core.GENERAL_PREISACH_CELLS
            and nev <= _core.GENERAL_EVERETT_CELLS and nc <= _core.MAX_CREEP_MODES)


def _pi_list(spec: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """(thresholds, weights) per transfer of a classical-PI front end: what the paper runtime takes."""
    return [(np.asarray(spec[k].thresholds, float), np.asarray(spec[k].weights, float)) for k in TRANSFERS]


def _pick(scalar: str, fits: bool, fixed, fixed_float, dynamic, what: str):
    if scalar not in ("double", "float"):
        raise PiezoUIOError(f"scalar: expected 'double' or 'float', got {scalar!r}")
    if scalar == "float":
        if not fits:
            raise PiezoUIOError(f"{what}: the float build has fixed sizes only and this one does not fit them")
        return fixed_float
    return fixed if fits else dynamic


def _as_rows(a, name: str, n: int | None = None, copy: bool = True) -> np.ndarray:
    try:
        raw = np.asarray(a)
    except (TypeError, ValueError) as exc:
        raise PiezoUIOError(f"{name}: not a numeric array ({exc})") from None
    if raw.dtype.kind == "c":  # (a cast to float would drop the imaginary part)
        raise PiezoUIOError(f"{name}: complex values; expected real numbers")
    if raw.dtype.kind not in "biuf":
        raise PiezoUIOError(f"{name}: expected real numbers, got an array of type {raw.dtype}")
    arr = np.ascontiguousarray(raw, dtype=float) if copy else np.asarray(raw, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2 or (n is not None and arr.shape[0] != n):
        want = f"({n}, 2)" if n is not None else "(N, 2)"
        raise PiezoUIOError(f"{name}: expected an array of shape {want}, got {arr.shape}")
    return arr


def _beyond_limit_as_nan(a: np.ndarray) -> np.ndarray:
    """``a``, or a copy of it with every value beyond INPUT_LIMIT replaced by NaN (the caller's array
    is never changed)."""
    bad = ~(np.abs(a) <= INPUT_LIMIT)
    if bad.any():
        a = a.copy()
        a[bad] = np.nan
    return a


class Plant:
    """The plant of Eq. 1 in C++: ``simulate(U, F) -> delta``, state kept between calls."""

    def __init__(self, model: Model, scalar: str = "double", front_end=None):
        if not isinstance(model, Model):
            raise ModelError("Plant(model): expected a piezo_uio.model.model.Model")
        self.model = model
        self.discrete = discretize(model)
        d = self.discrete
        spec = model_front_end(model) if front_end is None else front_end_spec(front_end, "Plant", "front_end")
        self.front_end = spec
        if is_classical_pi(spec):
            pis = _pi_list(spec)
            fits = d.n <= _core.PAPER_STATES and max(r.size for r, _ in pis) <= _core.PAPER_HYSTERONS
            cls = _pick(scalar, fits, _core.PlantPaper, _core.PlantPaperFloat, _core.PlantDynamic, "Plant")
            self._core = cls(d.Ad, d.Bd, d.C, d.E, pis)
        else:
            fits = d.n <= _core.PAPER_STATES and _general_fits(spec)
            cls = _pick(scalar, fits, _core.PlantGeneral, _core.PlantGeneralFloat, _core.PlantGeneral, "Plant")
            self._core = cls(d.Ad, d.Bd, d.C, d.E, core_transfers(spec), float(model.sample_time))
        self.scalar = scalar

    def simulate(self, U, F=None) -> np.ndarray:
        """U (N, 2) [V], F (N, 2) [mN] or None (zero force) -> delta (N, 2) [um]."""
        return self.simulate_with_status(U, F)[0]

    def simulate_with_status(self, U, F=None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`simulate` and the status of each sample (N,) (STATUS_VOLTAGE_HELD, STATUS_FORCE_HELD
        bits, 0 for a sample run as given). A U or F component beyond ``limits.INPUT_LIMIT`` (1e6 V, mN)
        is held like a non-finite one, as the observers do: no piezo's drive or force, and the plant's
        products would overflow. ModelError when the response overflows anyway (it is never returned
        as inf or NaN rows)."""
        U = _beyond_limit_as_nan(_as_rows(U, "U"))
        if F is not None:
            F = _beyond_limit_as_nan(_as_rows(F, "F", U.shape[0]))
        delta, status = self._core.simulate(U, F)
        bad = np.flatnonzero(~np.all(np.isfinite(delta), axis=1))
        if bad.size:
            raise ModelError(f"the simulated displacement overflows at sample {int(bad[0])}: the model's "
                             "values are too large for these inputs")
        return delta, np.asarray(status)

    def step(self, Uy: float, Uz: float, Fy: float = 0.0, Fz: float = 0.0) -> tuple[float, float, int]:
        """One sample -> (y, z, status): status bits STATUS_VOLTAGE_HELD (a non-finite U) and
        STATUS_FORCE_HELD (a non-finite F), 0 for a sample run as given."""
        return self._core.step(Uy, Uz, Fy, Fz)

    def reset(self) -> None:
        self._core.reset()

    @property
    def state(self) -> np.ndarray:
        return np.asarray(self._core.state)[: self.discrete.n]


@dataclass
class EstimateChunk:
    """Estimator output for N samples: F_hat (N, 2) [mN], delta_hat (N, 2) [um], x_hat (N, nx),
    status (N,) uint8 (bit flags, 0 = valid sample), valid (N,) bool."""

    F_hat: np.ndarray
    delta_hat: np.ndarray
    x_hat: np.ndarray
    status: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        return self.status == 0


class Estimator:
    """A designed observer (:class:`piezo_uio.observer.file.Observer`) running in C++. ``model`` is None (the
    observer's own Model), or a Model; ``front_end`` a ``hysteresis`` section (docs/hysteresis.md) that
    replaces the model's. ``self.model`` is None for a front end given without a model."""

    def __init__(self, observer, model: Model | None = None, scalar: str = "double", front_end=None):
        from piezo_uio.observer.file import Observer

        if not isinstance(observer, Observer):
            raise PiezoUIOError("Estimator(observer): expected a piezo_uio.observer.file.Observer")
        if front_end is not None:  # (the observer's model is not needed: the front end is this one)
            spec = front_end_spec(front_end, "Estimator", "front_end")
        else:
            if model is None:
                model = observer.model
            if model is None:
                raise PiezoUIOError("Estimator(observer): the observer has no model; give model= or front_end=")
            spec = model_front_end(model)
        self.front_end = spec
        nw, nx = observer.Ao.shape[0], observer.nx
        o = observer
        if is_classical_pi(spec):
            pis = _pi_list(spec)
            fits = (
                nw <= _core.PAPER_OBSERVER_STATES
                and nx <= _core.PAPER_STATES
                and max(r.size for r, _ in pis) <= _core.PAPER_HYSTERONS
            )
            cls = _pick(scalar, fits, _core.ObserverPaper, _core.ObserverPaperFloat, _core.ObserverDynamic, "Estimator")
            self._core = cls(o.Ao, o.Bo, o.Co, o.Do, o.Cp, o.Dp, pis)
        else:
            fits = nw <= _core.PAPER_OBSERVER_STATES and nx <= _core.PAPER_STATES and _general_fits(spec)
            cls = _pick(scalar, fits, _core.ObserverGeneral, _core.ObserverGeneralFloat, _core.ObserverGeneral,
                        "Estimator")
            self._core = cls(o.Ao, o.Bo, o.Co, o.Do, o.Cp, o.Dp, core_transfers(spec), float(o.Ts))
        self.observer = observer
        self.model = model
        self.scalar = scalar
        self.nx = nx

    def run(self, U, delta, with_state: bool = True) -> EstimateChunk:
        """U (N, 2) [V], delta (N, 2) [um] -> EstimateChunk; the state carries over to the next call."""
        U = _as_rows(U, "U")
        delta = _as_rows(delta, "delta", U.shape[0])
        F, d, x, status = self._core.run(U, delta, with_state)
        return EstimateChunk(F_hat=F, delta_hat=d, x_hat=x, status=status)

    def run_rows(self, t, U, delta, with_state: bool = True, out: np.ndarray | None = None,
                 status: np.ndarray | None = None, F=None,
                 errors: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`run`, into the rows of the estimate output: t (N,), U (N, 2), delta (N, 2) ->
        (rows (N, 6 + nx) = [t, F_hat, delta_hat, x_hat, valid (1.0 / 0.0)], status (N,) uint8); without
        states the x_hat columns are left out (N, 6). Same numbers as :meth:`run`. The inputs may be strided
        views (columns of a log block; not copied). ``out`` / ``status``: reusable buffers (C-contiguous
        float64 (M >= N, 6 + nx), uint8 (M >= N,)) to fill instead of new arrays; the results are then views
        of their first N rows. ``F`` (N, 2) reference forces with ``errors`` (a float64 (6,) array): the
        error sums of :class:`piezo_uio.pipeline.summary.ErrorAccumulator` over the valid rows are accumulated into
        ``errors`` (counts y, z; sums of squares y, z; max |error| y, z) in the same pass."""
        t = np.asarray(t, dtype=float)
        if t.ndim != 1:
            raise PiezoUIOError(f"t: expected a 1-D array, got shape {t.shape}")
        U = _as_rows(U, "U", t.shape[0], copy=False)
        delta = _as_rows(delta, "delta", t.shape[0], copy=False)
        if F is not None:
            F = _as_rows(F, "F", t.shape[0], copy=False)
            if errors is None:
                raise PiezoUIOError("run_rows: F needs an errors array (float64, shape (6,)) to accumulate into")
        return self._core.run_rows(t, U, delta, bool(with_state), out, status, F, errors)

    def step(self, Uy: float, Uz: float, y: float, z: float) -> int:
        return self._core.step(Uy, Uz, y, z)

    @property
    def force(self) -> np.ndarray:
        return np.asarray(self._core.force)

    def reset(self) -> None:
        self._core.reset()

    def start(self, U=None, delta=None, initial_state="estimate", window_s: float | None = None,
              initial_force=None):
        """Reset and start from the hysteresis memory state a log begins in
        (:mod:`piezo_uio.runtime.initial_state`). ``initial_state``: "estimate" (default: found from the
        first samples of U, delta (N, 2), which must start at rest with no contact), "demagnetised"
        (start from zero), or an earlier excursion (v_y, v_z) [V]. ``initial_force`` (2,) [mN]: a known
        contact force at the start ("estimate" only; the observer starts estimating it). Returns the
        :class:`~piezo_uio.runtime.initial_state.InitialState` (its ``warning`` says, in one line, when the
        start could not be explained and the closest or the demagnetised state was taken), or None for
        "demagnetised"."""
        from piezo_uio.runtime import initial_state as ist

        self._core.reset()
        ts = float(self.observer.Ts)
        usage = (f"Estimator.start: initial_state must be 'estimate', 'demagnetised' or (v_y, v_z) volts, "
                 f"got {initial_state!r}")
        if isinstance(initial_state, str) and initial_state not in ("estimate", "demagnetised"):
            raise PiezoUIOError(usage)
        if initial_force is not None and not (isinstance(initial_state, str) and initial_state == "estimate"):
            raise PiezoUIOError("Estimator.start: initial_force needs initial_state='estimate'")
        if isinstance(initial_state, str) and initial_state == "demagnetised":
            return None
        if isinstance(initial_state, str):
            if U is None or delta is None:
                raise PiezoUIOError("Estimator.start: initial_state='estimate' needs the log's first U and delta")
            vr = getattr(self.model, "voltage_range", None)
            shift, force = None, None
            if initial_force is not None:
                if self.model is None:
                    raise PiezoUIOError("Estimator.start: initial_force needs the model's compliance")
                force = np.asarray(initial_force, float).reshape(2)
                shift = ist.rest_target(np.zeros(2), self.model.compliance, force)
            found = ist.find_initial_state(self.front_end, ts, U, delta, vr,
                                           ist.REST_WINDOW_S if window_s is None else window_s, shift)
            found.initial_force = force
        else:
            try:
                v = np.asarray(initial_state, float).reshape(2)
            except (TypeError, ValueError):
                raise PiezoUIOError(usage) from None
            if not np.all(np.isfinite(v)):
                raise PiezoUIOError(f"Estimator.start: the excursion must be finite, got {initial_state!r}")
            found = ist.InitialState(v, np.full(2, np.nan), np.full(2, np.nan), 0, True, None)
        if found.at_rest:
            ist.start_core(self._core, found.excursion, self.observer, found.measured)
        elif np.any(found.excursion != 0):
            ist.start_core(self._core, found.excursion, self.observer)
        return found
