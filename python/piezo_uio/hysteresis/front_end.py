"""The numpy front end g = Gamma(U) of a model: the operator of each transfer (:func:`build_operator`),
the four of a model (:class:`FrontEnd`, :func:`front_end`), and :func:`sequential_reference`, a plain
per-sample loop of the definitions that the vectorised operators are tested against."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Sequence

import numpy as np

from piezo_uio.errors import ModelError
from piezo_uio.hysteresis.creep import CreepOperator
from piezo_uio.hysteresis.everett import EverettOperator, _EverettMemory, _EverettTables
from piezo_uio.hysteresis.play import APIOperator, PIOperator
from piezo_uio.hysteresis.preisach import PreisachOperator, preisach_centres
from piezo_uio.model.conventions import TRANSFERS, input_index
from piezo_uio.model.hysteresis_params import (
    APIParams,
    EverettParams,
    PIParams,
    PreisachParams,
    check_params,
    parse_hysteresis,
    parse_hysteresis_section,
)

__all__ = ["build_operator", "FrontEnd", "front_end", "model_ranges", "sequential_reference"]


def build_operator(spec, sample_time: float | None = None, source: str = "<operator>"):
    """An operator from a parameter object or a model-file dictionary ({"kind": ...}); creep needs the
    model's ``sample_time`` [s]."""
    p = parse_hysteresis(spec, source, "hysteresis") if isinstance(spec, Mapping) else spec
    check_params(p, source, "hysteresis")
    if isinstance(p, APIParams):
        op = APIOperator(p)
    elif isinstance(p, PIParams):
        op = PIOperator(p)
    elif isinstance(p, EverettParams):
        op = EverettOperator(p)
    else:
        op = PreisachOperator(p)
    if p.creep is not None:
        if sample_time is None:
            raise ModelError(f"{source}: creep needs the model's sample time")
        return CreepOperator(op, p.creep, sample_time)
    return op


class FrontEnd:
    """The four operators of a model: ``run(U (N, 2)) -> g (N, 4)`` = [Gamma_yy(Uy), Gamma_yz(Uz),
    Gamma_zy(Uy), Gamma_zz(Uz)]; state carries over between calls, ``reset()`` to rest."""

    def __init__(self, hysteresis: Mapping[str, Any], sample_time: float, source: str = "<front end>"):
        params = parse_hysteresis_section(hysteresis, source)
        self.ops = [build_operator(params[k], sample_time, source) for k in TRANSFERS]

    def reset(self) -> None:
        for op in self.ops:
            op.reset()

    def run(self, U) -> np.ndarray:
        U = np.asarray(U, dtype=np.float64)
        if U.ndim != 2 or U.shape[1] != 2:
            raise ModelError(f"U: expected shape (N, 2), got {U.shape}")
        g = np.empty((U.shape[0], len(TRANSFERS)))
        for t, (k, op) in enumerate(zip(TRANSFERS, self.ops)):
            g[:, t] = op.run(U[:, input_index(k)])
        return g


def front_end(model) -> FrontEnd:
    """The Python front end g = Gamma(U) of a model (every kind, with creep)."""
    return FrontEnd(model.hysteresis, model.sample_time)


_DRIVE_RANGE = 10.0  # V: the drive range of a model without a calibrated voltage range (+-10 V)
_SWEEP = 100  # samples per leg of the sweep (the largest output is at a leg's end: few samples suffice)


def model_ranges(model) -> dict[str, float]:
    """The magnitudes a log of ``model`` should have, per canonical column: Uy, Uz its voltage range
    (the largest bound of ``voltage_range``, else the +-10 V drive range) [V]; y, z its displacement
    range [um]: the largest |Gamma_i1(Uy)| + |Gamma_i2(Uz)| of the front end (without creep) over a sweep
    of each input 0 -> +max -> -max -> +max (D has unit DC gain: the static gains are in Gamma). For the
    plausibility checks of a log read without units (:func:`piezo_uio.logs.units.implausible`); a
    displacement range that is not a positive number (a front end of zero weights) is left out."""
    if not hasattr(model, "hysteresis") or not hasattr(model, "sample_time"):
        raise TypeError(f"model_ranges needs a Model, got {type(model).__name__}")
    vr = getattr(model, "voltage_range", None) or {}
    volts = {c: max((abs(float(b)) for b in vr.get(c, ())), default=_DRIVE_RANGE) or _DRIVE_RANGE
             for c in ("Uy", "Uz")}
    legs = np.r_[np.linspace(0, 1, _SWEEP), np.linspace(1, -1, 2 * _SWEEP), np.linspace(-1, 1, 2 * _SWEEP)]
    # without creep (a slow drift of a few per cent: nothing to a 100x check, and its loop is the cost)
    params = parse_hysteresis_section(model.hysteresis, "model")
    g = np.empty((legs.size, len(TRANSFERS)))
    for j, k in enumerate(TRANSFERS):
        u = legs * volts["Uy" if input_index(k) == 0 else "Uz"]
        g[:, j] = build_operator(dataclasses.replace(params[k], creep=None)).run(u)
    g = np.abs(g).max(axis=0)
    rows = {name: [TRANSFERS.index(k) for k in TRANSFERS if k[0] == name[0]] for name in ("y", "z")}
    disp = {name: float(sum(g[i] for i in idx)) for name, idx in rows.items()}
    # (a front end without output, or one beyond float range, has no range to check against: left out)
    return {**volts, **{k: v for k, v in disp.items() if math.isfinite(v) and v > 0}}


def sequential_reference(params, u: Sequence[float], sample_time: float | None = None) -> np.ndarray:
    """A plain per-sample loop of the definitions (slow; for tests of the vectorised forms)."""
    u = [float(x) for x in u]
    out = []
    if isinstance(params, EverettParams):
        ev = _EverettTables(params.edges, params.weights)
        mem = _EverettMemory(ev)
        F0 = mem.output()
        last = 0.0
        for x in u:
            if math.isfinite(x):
                last = x
                mem.step(x)
            out.append(mem.output() - F0 + params.linear * last)
    elif isinstance(params, PreisachParams):
        c = preisach_centres(params.edges)
        ii, jj = np.tril_indices(c.size)
        R0 = (c[ii] + c[jj] < 0).astype(float)
        R = R0.copy()
        last = 0.0
        for x in u:
            if math.isfinite(x):
                last = x
                for q in range(R.size):
                    if x >= c[ii[q]]:
                        R[q] = 1.0
                    elif x <= c[jj[q]]:
                        R[q] = 0.0
            out.append(float(np.dot(params.weights, R - R0)) + params.linear * last)
    else:
        r, w = params.thresholds, params.weights
        s = np.zeros(r.size)
        last = 0.0
        for x in u:
            if math.isfinite(x):
                s = np.maximum(x - r, np.minimum(x + r, s))
                last = x
            g = float(np.dot(w, s))
            if isinstance(params, APIParams):
                g += sum(a * last ** p for p, a in enumerate(params.poly, start=2))
            out.append(g)
    h = np.array(out)
    if params.creep is None:
        return h
    a = np.exp(-float(sample_time) / params.creep.time_constants)
    z = np.zeros(a.size)
    g = np.empty_like(h)
    for k, hk in enumerate(h):
        z = a * z + (1 - a) * hk
        g[k] = hk + float(np.dot(params.creep.gains, z))
    return g
