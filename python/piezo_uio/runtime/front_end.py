"""The hysteresis front end g = Gamma(U) of model file version 2, run by the C++ core.

docs/hysteresis.md defines the operators (``pi``, ``api``, ``preisach``, ``everett``, each optionally
followed by ``creep``); this module is the interface between a model file's ``hysteresis`` section (plain dicts in
that format, version 1 entries ``{"thresholds", "weights"}`` included) and the compiled front end
``piezo_uio._core.Hysteresis`` (and the general observer / plant of :mod:`piezo_uio.runtime.plant`)::

    from piezo_uio.runtime.front_end import core_front_end
    fe = core_front_end(model_dict["hysteresis"], Ts=5e-5)
    g = fe.run(U)            # U (N, 2) [V] -> g (N, 4) [um], columns yy, yz, zy, zz

Functions:

* :func:`front_end_spec` validates a ``hysteresis`` section (a mapping yy, yz, zy, zz -> entry) and
  returns the canonical form {key: entry} (numpy arrays; ``kind`` always set; ``creep`` None or a dict),
  raising :class:`piezo_uio.errors.ModelError` with the parameter's path (``hysteresis.yy.edges[3]``).
* :func:`model_front_end` takes it from a model (a :class:`piezo_uio.model.model.Model` or a model-file dict)
  with the DC normalisation of D applied as the spec says (weights, poly, Preisach / everett weights and
  linear terms times the DC gain of D_ij; creep gains unchanged).
* :func:`is_classical_pi` says whether every transfer is a classical PI without creep (the fixed-size
  paper runtime handles those; the general front end everything else).
* :func:`core_front_end` builds the compiled front end; :func:`core_transfers` the argument list that
  ``_core.Hysteresis``, ``_core.ObserverGeneral`` and ``_core.PlantGeneral`` take.

Unknown keys of an entry are ignored (they belong to the model file, e.g. notes of the identification).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from piezo_uio.errors import ModelError

__all__ = [
    "KINDS",
    "MAX_CREEP_MODES",
    "MAX_POLY",
    "front_end_spec",
    "transfer_spec",
    "model_front_end",
    "is_classical_pi",
    "scale_transfer",
    "core_transfers",
    "core_front_end",
    "front_end_sizes",
    "front_end_cells",
    "example_front_end",
]

TRANSFERS = ("yy", "yz", "zy", "zz")
KINDS = ("pi", "api", "preisach", "everett")
CELL_KINDS = ("preisach", "everett")  #: kinds on a grid of cells (edges, weights mu_ij, linear)
MAX_CREEP_MODES = 4  #: docs/hysteresis.md: at most 4 creep modes
MAX_POLY = 3  #: api: a_2 .. a_4
_DC_TOL = 1e-9  # relative DC-gain tolerance of "already normalised" (as piezo_uio.model.model)


def _err(where: str, msg: str) -> ModelError:
    return ModelError(f"{where}: {msg}")


def _numbers(entry: Mapping, key: str, where: str, min_len: int = 0) -> np.ndarray:
    path = f"{where}.{key}"
    if key not in entry:
        raise _err(path, "missing")
    val = entry[key]
    if isinstance(val, (str, bytes)) or not hasattr(val, "__len__"):
        raise _err(path, f"expected a list of numbers, got {type(val).__name__}")
    out = np.empty(len(val))
    for i, v in enumerate(val):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise _err(f"{path}[{i}]", f"expected a number, got {v!r}"[:200])
        f = float(v)
        if not math.isfinite(f):
            raise _err(f"{path}[{i}]", f"must be finite, got {f!r}")
        out[i] = f
    if out.size < min_len:
        raise _err(path, f"needs at least {min_len} value(s), got {out.size}")
    return out


def _one_sign(w: np.ndarray, path: str) -> None:
    nz = w[w != 0]
    if nz.size and not (np.all(nz > 0) or np.all(nz < 0)):
        i = int(np.flatnonzero(np.sign(w) == -np.sign(nz[0]))[0])
        raise _err(f"{path}[{i}]", f"weight {w[i]!r} has the opposite sign to the first non-zero weight "
                                   "(weights of one sign, docs/hysteresis.md)")


def _increasing(a: np.ndarray, path: str, what: str) -> None:
    for i in range(1, a.size):
        if not a[i] > a[i - 1]:
            raise _err(f"{path}[{i}]", f"{what} must be strictly increasing ({a[i - 1]!r} then {a[i]!r})")


def transfer_spec(entry, where: str = "hysteresis.yy") -> dict:
    """One transfer's entry (docs/hysteresis.md; a version 1 PI object, or anything with ``thresholds``
    and ``weights`` attributes such as :class:`piezo_uio.model.model.PIParams`) -> the canonical dict."""
    if not isinstance(entry, Mapping):
        if hasattr(entry, "thresholds") and hasattr(entry, "weights"):
            entry = {"kind": "pi", "thresholds": list(np.asarray(entry.thresholds, float)),
                     "weights": list(np.asarray(entry.weights, float))}
        else:
            raise _err(where, f"expected an object (dict), got {type(entry).__name__}")
    kind = entry.get("kind", "pi")
    if kind not in KINDS:
        raise _err(f"{where}.kind", f"expected one of {', '.join(KINDS)}, got {kind!r}"[:200])
    out: dict = {"kind": kind}
    if kind in ("pi", "api"):
        r = _numbers(entry, "thresholds", where, 1)
        w = _numbers(entry, "weights", where, 1)
        if w.size != r.size:
            raise _err(f"{where}.weights", f"needs as many weights as thresholds ({r.size}), got {w.size}")
        if r[0] < 0:
            raise _err(f"{where}.thresholds[0]", f"thresholds must be >= 0, got {r[0]!r}")
        _increasing(r, f"{where}.thresholds", "thresholds")
        _one_sign(w, f"{where}.weights")
        out["thresholds"], out["weights"] = r, w
        if kind == "api":
            p = _numbers(entry, "poly", where) if "poly" in entry else np.zeros(0)
            if p.size > MAX_POLY:
                raise _err(f"{where}.poly", f"at most {MAX_POLY} coefficients (a_2 .. a_4), got {p.size}")
            out["poly"] = p
    else:
        e = _numbers(entry, "edges", where, 2)
        _increasing(e, f"{where}.edges", "edges")
        n = e.size - 1
        mu = _numbers(entry, "weights", where)
        if mu.size != n * (n + 1) // 2:
            raise _err(f"{where}.weights", f"{n} cells need N (N + 1) / 2 = {n * (n + 1) // 2} weights, got {mu.size}")
        out["edges"], out["weights"] = e, mu
        lin = entry.get("linear", 0.0)
        if isinstance(lin, bool) or not isinstance(lin, (int, float, np.integer, np.floating)) \
                or not math.isfinite(float(lin)):
            raise _err(f"{where}.linear", f"expected a finite number, got {lin!r}"[:200])
        out["linear"] = float(lin)
    creep = entry.get("creep")
    if creep is None:
        out["creep"] = None
    else:
        cw = f"{where}.creep"
        if not isinstance(creep, Mapping):
            raise _err(cw, f"expected an object (dict), got {type(creep).__name__}")
        tau = _numbers(creep, "time_constants", cw)
        c = _numbers(creep, "gains", cw)
        if c.size != tau.size:
            raise _err(f"{cw}.gains", f"needs as many gains as time constants ({tau.size}), got {c.size}")
        if tau.size > MAX_CREEP_MODES:
            raise _err(f"{cw}.time_constants", f"at most {MAX_CREEP_MODES} modes, got {tau.size}")
        for i, t in enumerate(tau):
            if not t > 0:
                raise _err(f"{cw}.time_constants[{i}]", f"must be > 0 s, got {t!r}")
        out["creep"] = {"time_constants": tau, "gains": c} if tau.size else None
    return out


def front_end_spec(hysteresis, source: str = "hysteresis") -> dict:
    """Validate a ``hysteresis`` section (mapping yy, yz, zy, zz -> entry) -> {key: canonical entry}."""
    if not isinstance(hysteresis, Mapping):
        raise _err(source, f"expected an object with keys {', '.join(TRANSFERS)}, got {type(hysteresis).__name__}")
    missing = [k for k in TRANSFERS if k not in hysteresis]
    if missing:
        raise _err(source, f"missing transfer(s) {', '.join(missing)}")
    return {k: transfer_spec(hysteresis[k], f"{source}.{k}") for k in TRANSFERS}


def scale_transfer(spec: dict, gain: float) -> dict:
    """The entry with its static gain multiplied by ``gain`` (the DC normalisation of docs/hysteresis.md:
    weights, poly and Preisach weights scaled, creep gains unchanged)."""
    out = dict(spec)
    out["weights"] = spec["weights"] * gain
    if "poly" in spec:
        out["poly"] = spec["poly"] * gain
    if "linear" in spec:
        out["linear"] = spec["linear"] * gain
    return out


def _dc_gain(tr, where: str) -> float:
    if not isinstance(tr, Mapping) or "num" not in tr or "den" not in tr:
        raise _err(where, "expected an object with num and den")
    num = _numbers(tr, "num", where, 1)
    den = _numbers(tr, "den", where, 1)
    if den[-1] == 0:
        raise _err(f"{where}.den", "D(0) is infinite (den ends in 0): cannot normalise")
    return float(num[-1] / den[-1])


def model_front_end(model, source: str = "model") -> dict:
    """The front end of a model: a :class:`piezo_uio.model.model.Model` (its file dictionary, normalised) or a
    model-file dict (normalised here when its D_ij(0) != 1, as the spec says) -> front_end_spec."""
    if hasattr(model, "to_dict") and not isinstance(model, Mapping):
        d = model.to_dict()
    elif isinstance(model, Mapping):
        d = model
    else:
        raise _err(source, f"expected a Model or a model-file dict, got {type(model).__name__}")
    if "hysteresis" not in d:
        raise _err(f"{source}.hysteresis", "missing (the front end is needed)")
    spec = front_end_spec(d["hysteresis"], f"{source}.hysteresis")
    dyn = d.get("dynamics")
    if isinstance(dyn, Mapping):
        for k in TRANSFERS:
            if k in dyn:
                g = _dc_gain(dyn[k], f"{source}.dynamics.{k}")
                if abs(g - 1.0) > _DC_TOL:
                    spec[k] = scale_transfer(spec[k], g)
    return spec


def is_classical_pi(spec: dict) -> bool:
    """True when every transfer is a classical PI without creep (the paper's runtime)."""
    return all(e["kind"] == "pi" and e.get("creep") is None for e in spec.values())


def front_end_sizes(spec: dict) -> tuple[int, int, int]:
    """(most hysterons of a pi / api transfer, most cells of a preisach or everett transfer, most creep
    modes) of a spec. (The general runtime has one cell budget for both kinds, GENERAL_PREISACH_CELLS.)"""
    nh = max((e["thresholds"].size for e in spec.values() if e["kind"] not in CELL_KINDS), default=0)
    npc = max(front_end_cells(spec))
    nc = max((e["creep"]["time_constants"].size for e in spec.values() if e.get("creep")), default=0)
    return nh, npc, nc


def front_end_cells(spec: dict) -> tuple[int, int]:
    """(most cells of a preisach transfer, most cells of an everett transfer) of a spec (0: none)."""
    return tuple(max((e["edges"].size - 1 for e in spec.values() if e["kind"] == kind), default=0)
                 for kind in CELL_KINDS)


def core_transfers(spec: dict) -> list[dict]:
    """The four transfer dicts (yy, yz, zy, zz; plain lists) that the compiled classes take."""
    out = []
    for k in TRANSFERS:
        e = spec[k]
        d = {key: (list(map(float, v)) if isinstance(v, np.ndarray) else v) for key, v in e.items() if key != "creep"}
        if e.get("creep"):
            d["creep"] = {key: list(map(float, v)) for key, v in e["creep"].items()}
        out.append(d)
    return out


def core_front_end(hysteresis, Ts: float):
    """The compiled front end (``piezo_uio._core.Hysteresis``) of a ``hysteresis`` section (raw dicts,
    or the result of :func:`front_end_spec` / :func:`model_front_end`) with sample time Ts [s]:
    ``run(U (N, 2)) -> g (N, 4)``, ``step(Uy, Uz) -> g (4,)``, ``reset()``."""
    from piezo_uio import _core

    Ts = float(Ts)
    if not (math.isfinite(Ts) and Ts > 0):
        raise ModelError(f"sample_time: must be positive and finite, got {Ts!r}")
    spec = hysteresis if _is_spec(hysteresis) else front_end_spec(hysteresis)
    return _core.Hysteresis(core_transfers(spec), Ts)


def _is_spec(h) -> bool:
    return (isinstance(h, Mapping) and all(k in h for k in TRANSFERS)
            and all(isinstance(h[k], dict) and "kind" in h[k] and "creep" in h[k]
                    and isinstance(h[k].get("weights"), np.ndarray) for k in TRANSFERS))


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
