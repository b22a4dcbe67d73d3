"""The hysteresis front end g = Gamma(U) of model file version 2, run by the C++ core.

docs/hysteresis.md defines the operators (``pi``, ``api``, ``preisach``, ``everett``, each optionally
followed by ``creep``). A front end here is the typed form the model loader produces: {key: parameter
object} for key in TRANSFERS (:mod:`piezo_uio.model.hysteresis_params`, validated and DC-normalised
once, when the model is read); this module hands it to the compiled front end
``piezo_uio._core.Hysteresis`` (and the general observer / plant of :mod:`piezo_uio.runtime.plant`)::

    from piezo_uio.runtime.front_end import core_front_end
    fe = core_front_end(model.hysteresis, Ts=model.sample_time)
    g = fe.run(U)            # U (N, 2) [V] -> g (N, 4) [um], columns yy, yz, zy, zz

Functions:

* :func:`front_end_spec` reads a ``hysteresis`` section given on its own (model-file entries, version 1
  ``{"thresholds", "weights"}`` included, or parameter objects) through the model's parser
  (:func:`piezo_uio.model.hysteresis_params.parse_hysteresis_section`; errors name the source and the
  parameter's path, ``front_end.yy.edges[3]``);
* :func:`model_front_end` takes it from a model (a :class:`piezo_uio.model.model.Model`, or a model-file
  dict read through :meth:`Model.from_dict <piezo_uio.model.model.Model.from_dict>`, which applies the DC
  normalisation);
* :func:`is_classical_pi` says whether every transfer is a classical PI without creep (the fixed-size
  paper runtime handles those; the general front end everything else);
* :func:`core_front_end` builds the compiled front end; :func:`core_transfers` the argument list that
  ``_core.Hysteresis``, ``_core.ObserverGeneral`` and ``_core.PlantGeneral`` take.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from piezo_uio.errors import ModelError
from piezo_uio.model.conventions import CELL_KINDS, TRANSFERS
from piezo_uio.model.hysteresis_params import APIParams, PIParams, PreisachParams, parse_hysteresis_section
from piezo_uio.model.hysteresis_params import is_classical_pi as _is_classical_transfer
from piezo_uio.model.model import Model

__all__ = [
    "front_end_spec",
    "model_front_end",
    "is_classical_pi",
    "core_transfers",
    "core_front_end",
    "front_end_sizes",
    "front_end_cells",
    "example_front_end",
]


def front_end_spec(hysteresis, source: str = "<front end>", path: str = "hysteresis") -> dict:
    """{key: parameter object} of a ``hysteresis`` section (a mapping yy, yz, zy, zz -> entry: a
    model-file dictionary of any kind, or a parameter object), validated by the model's parser. The
    section is taken as it is: no DC normalisation (that belongs to a model, see :func:`model_front_end`)."""
    return parse_hysteresis_section(hysteresis, source, path)


def model_front_end(model, source: str = "model") -> dict:
    """{key: parameter object} of a model: a :class:`~piezo_uio.model.model.Model` (its hysteresis, already
    normalised) or a model-file dict (read by ``Model.from_dict(model, source)``, normalised there)."""
    if isinstance(model, Model):
        return dict(model.hysteresis)
    if isinstance(model, Mapping):
        return dict(Model.from_dict(model, source=source).hysteresis)
    raise ModelError(f"{source}: expected a Model or a model-file dict, got {type(model).__name__}")


def is_classical_pi(spec: Mapping) -> bool:
    """True when every transfer is a classical PI without creep (the paper's runtime)."""
    return all(_is_classical_transfer(spec[k]) for k in TRANSFERS)


def front_end_sizes(spec: Mapping) -> tuple[int, int, int]:
    """(most hysterons of a pi / api transfer, most cells of a preisach or everett transfer, most creep
    modes) of a spec. (The general runtime has one cell budget for both kinds, GENERAL_PREISACH_CELLS.)"""
    nh = max((p.thresholds.size for p in spec.values() if isinstance(p, (PIParams, APIParams))), default=0)
    npc = max(front_end_cells(spec))
    nc = max((len(p.creep) for p in spec.values() if p.creep is not None), default=0)
    return nh, npc, nc


def front_end_cells(spec: Mapping) -> tuple[int, int]:
    """(most cells of a preisach transfer, most cells of an everett transfer) of a spec (0: none)."""
    return tuple(max((p.cells for p in spec.values() if p.kind == kind), default=0) for kind in CELL_KINDS)


def _floats(a) -> list[float]:
    return [float(x) for x in a]


def _core_transfer(p) -> dict:
    """The dict of one transfer that the compiled classes take (plain lists)."""
    d: dict = {"kind": p.kind}
    if isinstance(p, (PIParams, APIParams)):
        d["thresholds"], d["weights"] = _floats(p.thresholds), _floats(p.weights)
        if isinstance(p, APIParams):
            d["poly"] = _floats(p.poly)
    elif isinstance(p, PreisachParams):
        d["edges"], d["weights"], d["linear"] = _floats(p.edges), _floats(p.weights), float(p.linear)
    if p.creep is not None:
        d["creep"] = {"time_constants": _floats(p.creep.time_constants), "gains": _floats(p.creep.gains)}
    return d


def core_transfers(spec: Mapping) -> list[dict]:
    """The four transfer dicts (yy, yz, zy, zz; plain lists) that the compiled classes take."""
    return [_core_transfer(spec[k]) for k in TRANSFERS]


def core_front_end(hysteresis, Ts: float):
    """The compiled front end (``piezo_uio._core.Hysteresis``) of a ``hysteresis`` section (parameter
    objects, e.g. ``model.hysteresis``, or model-file entries, read by :func:`front_end_spec`) with sample
    time Ts [s]: ``run(U (N, 2)) -> g (N, 4)``, ``step(Uy, Uz) -> g (4,)``, ``reset()``."""
    from piezo_uio import _core

    Ts = float(Ts)
    if not (math.isfinite(Ts) and Ts > 0):
        raise ModelError(f"sample_time: must be positive and finite, got {Ts!r}")
    return _core.Hysteresis(core_transfers(front_end_spec(hysteresis)), Ts)


def example_front_end(model, cells: int = 20, creep=((0.03, 0.03), (0.5, 0.02)), kind: str = "preisach") -> dict:
    """A model file version 2 front end for checks and benchmarks (tools/firmware_check.sh,
    tools/bench_front_end.py): yy and zz a ``cells``-cell Preisach (``kind`` "preisach" or "everett")
    over -10..10 V (relays near the diagonal: narrow loops), its total swing that of the model's PI over
    +-10 V, with creep modes ``creep`` = ((tau [s], gain), ...); the cross transfers keep the model's
    classical PIs. Not an identified model: a realistic size and shape."""
    if kind not in CELL_KINDS:
        raise ValueError(f"example_front_end: kind must be one of {', '.join(CELL_KINDS)}, got {kind!r}")
    hyst = model.to_dict()["hysteresis"]
    spec = {k: dict(hyst[k], kind="pi") for k in ("yz", "zy")}
    h = 20.0 / cells
    for k in ("yy", "zz"):
        gain = float(np.sum(hyst[k]["weights"]))  # um/V on the outer branches
        w = np.array([(0.7 if i == j else 0.15 * math.exp(-(i - j) / 2.0)) for i in range(cells) for j in range(i + 1)])
        w = w * gain * h * cells / np.sum(w)  # all-up minus all-down: gain * 20 V
        spec[k] = {"kind": kind, "edges": list(np.linspace(-10.0, 10.0, cells + 1)), "weights": list(w),
                   "creep": {"time_constants": [float(t) for t, _ in creep], "gains": [float(c) for _, c in creep]}}
    return spec
