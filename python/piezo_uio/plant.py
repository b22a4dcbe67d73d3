"""The compiled plant and observer runtime, wrapped for numpy use.

``Plant(model)`` runs the 2-DoF plant of Eq. 1 in C++ (exact zero-order hold of the well-conditioned
realisation of :mod:`piezo_uio.realization`); ``Estimator(observer)`` runs a designed observer
(:mod:`piezo_uio.design`) in C++. Both pick the fixed-size instantiation that firmware uses (12 model
states, 15 hysterons per PI, 20 observer states) when the model fits in it, and a dynamic-size one
otherwise; ``scalar="float"`` selects the single-precision build (fixed sizes only).

Arrays: U (N, 2) [V], F (N, 2) [mN], delta (N, 2) [um]; every batch call keeps the state, so a long log
can be processed chunk by chunk.

Front ends the compiled core does not run yet (model-file version 2: api, preisach, creep): the
front end g = Gamma(U) is computed in Python (:mod:`piezo_uio.hysteresis`) and fed to the same linear
update (runtime matrices of the observer, or Ad, Bd, C, E of the plant) in numpy, with the same status
flags and outputs. The one switch is :func:`python_front_end`: when the C++ core runs every kind, make
it return None for those models (or drop it) and both classes use the core again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _core
from .errors import ModelError, PiezoUIOError
from .model import TRANSFERS, Model
from .realization import discretize

__all__ = ["Plant", "Estimator", "EstimateChunk", "STATUS_VOLTAGE_HELD", "STATUS_MEASUREMENT_PREDICTED"]

STATUS_VOLTAGE_HELD = 1  #: U[k] was not finite: the last finite U was used
STATUS_MEASUREMENT_PREDICTED = 2  #: delta[k] was not finite: the observer's prediction was used
STATUS_FORCE_HELD = 4  #: (plant) F[k] was not finite: the last finite F was used


def python_front_end(model: Model):
    """THE SEAM between the compiled and the Python front end: None when the compiled core runs this
    model's Gamma (every transfer a classical PI without creep), else the Python front end
    (:class:`piezo_uio.hysteresis.FrontEnd`, ``run(U (N, 2)) -> g (N, 4)``, state kept)."""
    if model.is_classical_pi:
        return None
    from .hysteresis import front_end

    return front_end(model)


def _held_rows(a) -> np.ndarray:
    """(N,) bool: rows with a non-finite component."""
    return ~np.all(np.isfinite(a), axis=1)


class _PyPlant:
    """Python front end + the discrete plant: delta[k] = C x[k], x[k+1] = Ad x[k] + Bd v[k],
    v = g + E F (a non-finite F holds the last finite F: status 4; a non-finite U: the front end holds,
    status 1)."""

    def __init__(self, d, fe):
        self.Ad, self.Bd, self.C, self.E = (np.asarray(a, float) for a in (d.Ad, d.Bd, d.C, d.E))
        self.fe = fe
        self.reset()

    def reset(self):
        self.fe.reset()
        self.x = np.zeros(self.Ad.shape[0])
        self.F_last = np.zeros(2)
        self.g = np.zeros(4)

    def simulate(self, U, F):
        n = U.shape[0]
        status = np.where(_held_rows(U), STATUS_VOLTAGE_HELD, 0).astype(np.uint8)
        g = self.fe.run(U)
        if F is None:
            F = np.zeros((n, 2))
        else:
            F = np.array(F, float)
            bad = _held_rows(F)
            if np.any(bad):
                status[bad] |= STATUS_FORCE_HELD
                for k in np.flatnonzero(bad):
                    F[k] = F[k - 1] if k > 0 else self.F_last
        v = g + F @ self.E.T
        BV = v @ self.Bd.T
        X = np.empty((n, self.x.size))
        x = self.x
        Ad = self.Ad
        for k in range(n):
            X[k] = x
            x = Ad @ x + BV[k]
        self.x = x
        if n:
            self.F_last = F[-1].copy()
            self.g = g[-1].copy()
        return X @ self.C.T, status

    def step(self, uy, uz, fy, fz):
        d, st = self.simulate(np.array([[uy, uz]], float), np.array([[fy, fz]], float))
        return float(d[0, 0]), float(d[0, 1]), int(st[0])

    @property
    def state(self):
        return self.x.copy()

    @property
    def gamma(self):
        return self.g.copy()


class _PyObserver:
    """Python front end + the observer's runtime form (as :func:`piezo_uio.design.run_runtime`, state
    kept between calls): w[k+1] = Ao w + Bo u, out = Co w + Do u, u = [delta; g]; a non-finite delta[k]
    is replaced by Cp w + Dp g[k] (status 2), a non-finite U[k] holds the front end (status 1)."""

    def __init__(self, o, fe):
        self.Ao, self.Bo, self.Co, self.Do, self.Cp, self.Dp = (
            np.asarray(a, float) for a in (o.Ao, o.Bo, o.Co, o.Do, o.Cp, o.Dp))
        self.fe = fe
        self.nx = int(o.nx)
        self.reset()

    def reset(self):
        self.fe.reset()
        self.w = np.zeros(self.Ao.shape[0])
        self.out = np.zeros(self.Co.shape[0])

    def run(self, U, delta, with_state=True):
        U = np.asarray(U, float)
        delta = np.asarray(delta, float)
        n = U.shape[0]
        status = np.where(_held_rows(U), STATUS_VOLTAGE_HELD, 0).astype(np.uint8)
        rep = _held_rows(delta)
        status[rep] |= STATUS_MEASUREMENT_PREDICTED
        g = self.fe.run(U)
        u = np.hstack([np.where(rep[:, None], 0.0, delta), g])
        BoU = u @ self.Bo.T
        Bd = self.Bo[:, :2]
        W = np.empty((n, self.w.size))
        w = self.w
        Ao = self.Ao
        for k in range(n):
            W[k] = w
            if rep[k]:
                dk = self.Cp @ w + self.Dp @ u[k, 2:]
                u[k, :2] = dk
                w = Ao @ w + BoU[k] + Bd @ dk
            else:
                w = Ao @ w + BoU[k]
        self.w = w
        out = W @ self.Co.T + u @ self.Do.T
        if n:
            self.out = out[-1].copy()
        x = out[:, 4:4 + self.nx] if with_state else np.zeros((n, 0))
        return out[:, :2].copy(), out[:, 2:4].copy(), np.ascontiguousarray(x), status

    def run_rows(self, t, U, delta, with_state, out, status, F, errors):
        n = t.shape[0]
        Fh, dh, x, st = self.run(U, delta, with_state)
        w = 6 + x.shape[1]
        rows = np.empty((n, w)) if out is None else out[:n]
        if rows.shape[1] != w:
            raise PiezoUIOError(f"out: expected {w} columns, got {rows.shape[1]}")
        rows[:, 0] = t
        rows[:, 1:3] = Fh
        rows[:, 3:5] = dh
        rows[:, 5:5 + x.shape[1]] = x
        rows[:, -1] = st == 0
        stv = st if status is None else status[:n]
        if status is not None:
            stv[:] = st
        if F is not None:
            ok = st == 0
            e = Fh[ok] - np.asarray(F, float)[ok]
            errors[0:2] += ok.sum()
            errors[2:4] += np.sum(e ** 2, axis=0)
            if e.size:
                errors[4:6] = np.maximum(errors[4:6], np.max(np.abs(e), axis=0))
        return rows, stv

    def step(self, uy, uz, y, z):
        _, _, _, st = self.run(np.array([[uy, uz]], float), np.array([[y, z]], float))
        return int(st[0])

    @property
    def force(self):
        return self.out[:2].copy()


def _pi_list(model: Model) -> list[tuple[np.ndarray, np.ndarray]]:
    return [
        (np.asarray(model.hysteresis[k].thresholds, float), np.asarray(model.hysteresis[k].weights, float))
        for k in TRANSFERS
    ]


def _max_hysterons(model: Model) -> int:
    return max(len(model.hysteresis[k].weights) for k in TRANSFERS)


def _pick(scalar: str, fits: bool, fixed, fixed_float, dynamic, what: str):
    if scalar not in ("double", "float"):
        raise PiezoUIOError(f"scalar: expected 'double' or 'float', got {scalar!r}")
    if scalar == "float":
        if not fits:
            raise PiezoUIOError(f"{what}: the float build has fixed sizes only and this one does not fit them")
        return fixed_float
    return fixed if fits else dynamic


def _as_rows(a, name: str, n: int | None = None, copy: bool = True) -> np.ndarray:
    arr = np.ascontiguousarray(a, dtype=float) if copy else np.asarray(a, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2 or (n is not None and arr.shape[0] != n):
        want = f"({n}, 2)" if n is not None else "(N, 2)"
        raise PiezoUIOError(f"{name}: expected an array of shape {want}, got {arr.shape}")
    return arr


class Plant:
    """The plant of Eq. 1 in C++: ``simulate(U, F) -> delta``, state kept between calls."""

    def __init__(self, model: Model, scalar: str = "double"):
        if not isinstance(model, Model):
            raise ModelError("Plant(model): expected a piezo_uio.model.Model")
        self.model = model
        self.discrete = discretize(model)
        d = self.discrete
        fe = python_front_end(model)
        self.scalar = scalar
        if fe is not None:
            if scalar != "double":
                raise PiezoUIOError(f"Plant: the {'/'.join(sorted(set(model.hysteresis_kinds().values())))} "
                                    "front end runs in Python, in double precision only")
            self._core = _PyPlant(d, fe)
            return
        fits = self.discrete.n <= _core.PAPER_STATES and _max_hysterons(model) <= _core.PAPER_HYSTERONS
        cls = _pick(scalar, fits, _core.PlantPaper, _core.PlantPaperFloat, _core.PlantDynamic, "Plant")
        self._core = cls(d.Ad, d.Bd, d.C, d.E, _pi_list(model))

    def simulate(self, U, F=None) -> np.ndarray:
        """U (N, 2) [V], F (N, 2) [mN] or None (zero force) -> delta (N, 2) [um]."""
        U = _as_rows(U, "U")
        if F is not None:
            F = _as_rows(F, "F", U.shape[0])
        delta, _status = self._core.simulate(U, F)
        return delta

    def step(self, Uy: float, Uz: float, Fy: float = 0.0, Fz: float = 0.0) -> tuple[float, float, int]:
        """One sample -> (y, z, status)."""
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
    """A designed observer (:class:`piezo_uio.design.Observer`) running in C++."""

    def __init__(self, observer, model: Model | None = None, scalar: str = "double"):
        from .design import Observer  # local: design imports scipy's heavier parts

        if not isinstance(observer, Observer):
            raise PiezoUIOError("Estimator(observer): expected a piezo_uio.design.Observer")
        if model is None:
            model = Model.from_dict(observer.model, source="observer file: model")
        self.observer = observer
        self.model = model
        nw, nx = observer.Ao.shape[0], observer.nx
        self.observer = observer
        self.model = model
        self.scalar = scalar
        self.nx = nx
        fe = python_front_end(model)
        if fe is not None:
            if scalar != "double":
                raise PiezoUIOError(f"Estimator: the {'/'.join(sorted(set(model.hysteresis_kinds().values())))} "
                                    "front end runs in Python, in double precision only")
            self._core = _PyObserver(observer, fe)
            return
        fits = (
            nw <= _core.PAPER_OBSERVER_STATES
            and nx <= _core.PAPER_STATES
            and _max_hysterons(model) <= _core.PAPER_HYSTERONS
        )
        cls = _pick(scalar, fits, _core.ObserverPaper, _core.ObserverPaperFloat, _core.ObserverDynamic, "Estimator")
        o = observer
        self._core = cls(o.Ao, o.Bo, o.Co, o.Do, o.Cp, o.Dp, _pi_list(model))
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
        error sums of :class:`piezo_uio.estimate.ErrorAccumulator` over the valid rows are accumulated into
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
