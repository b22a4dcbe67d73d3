"""The hysteresis section of a model file (docs/hysteresis.md): one parameter dataclass per kind, and
the one parser and validator of the section (errors name the source and the key path).

Parameters (frozen dataclasses, float64, read-only arrays), one per kind:

* :class:`PIParams`        ``kind = "pi"``: thresholds r_i >= 0 strictly increasing, weights of one sign
* :class:`APIParams`       ``kind = "api"``: a PI plus ``poly`` = [a_2, .., a_P] (P <= 4) of u
* :class:`PreisachParams`  ``kind = "preisach"``: N + 1 strictly increasing edges, N (N + 1) / 2 weights
* :class:`EverettParams`   ``kind = "everett"``: the same fields, a continuous Preisach model (uniform
  density per cell, evaluated through its Everett function; output continuous in u)
* :class:`CreepParams`     optional on any kind: time constants tau_m > 0 [s] (<= 4), relative gains c_m

:func:`parse_hysteresis` reads one transfer's entry (version 1: ``{"thresholds", "weights"}``, a
classical PI), :func:`parse_hysteresis_section` the four of a section, :func:`check_params` validates a
parameter object, :func:`hysteresis_to_dict` writes the entry back and :func:`scaled` applies the DC
normalisation (the static gain of D_ij folded into Gamma_ij). The operators that run these parameters
are in :mod:`piezo_uio.hysteresis`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from piezo_uio.errors import ModelError
from piezo_uio.limits import INPUT_LIMIT, MAX_CELLS, MAX_HYSTERONS, MODEL_OUTPUT_LIMIT, MODEL_VOLTAGE_LIMIT
from piezo_uio.model.conventions import KINDS, MAX_CREEP_MODES, MAX_POLY, TRANSFERS
from piezo_uio.model.fields import (
    as_object,
    field_error,
    finite,
    frozen_array,
    get_key,
    number,
    only_transfer_keys,
    vector,
)

__all__ = [
    "CreepParams",
    "PIParams",
    "APIParams",
    "PreisachParams",
    "EverettParams",
    "HYSTERESIS_TYPES",
    "is_classical_pi",
    "check_params",
    "parse_hysteresis",
    "parse_hysteresis_section",
    "hysteresis_to_dict",
    "scaled",
]


def _freeze(params, *names) -> None:
    """Store the named fields of a frozen parameter dataclass as read-only float64 arrays (at least 1-D)."""
    for name in names:
        object.__setattr__(params, name, frozen_array(np.atleast_1d(getattr(params, name))))


def _same_fields(a, b, names) -> bool:
    """The named fields of ``a`` and ``b`` equal: arrays element for element, creep both None or equal."""
    for name in names:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray):
            same = np.array_equal(x, y)
        elif x is None or y is None:  # (creep: optional)
            same = x is None and y is None
        else:
            same = x == y
        if not same:
            return False
    return True


@dataclass(frozen=True, eq=False)
class CreepParams:
    """Creep modes after the hysteresis: z_m = a_m z_m + (1 - a_m) h, g = h + sum c_m z_m,
    a_m = exp(-Ts / tau_m). time_constants tau_m [s] (> 0, at most 4), gains c_m (relative, any sign)."""

    time_constants: np.ndarray
    gains: np.ndarray

    def __post_init__(self):
        _freeze(self, "time_constants", "gains")

    def __len__(self) -> int:
        return int(self.time_constants.size)

    def __eq__(self, other):
        if not isinstance(other, CreepParams):
            return NotImplemented
        return _same_fields(self, other, ("time_constants", "gains"))

    __hash__ = None

    def to_dict(self) -> dict:
        return {"time_constants": self.time_constants.tolist(), "gains": self.gains.tolist()}

    @property
    def static_factor(self) -> float:
        """1 + sum c_m: the static gain of the transfer relative to that of h."""
        return 1.0 + float(np.sum(self.gains))


@dataclass(frozen=True, eq=False)
class PIParams:
    """A classical Prandtl-Ishlinskii operator: thresholds r_k [V] and weights w_k (float64); optional
    creep. ``kind`` is "pi"."""

    thresholds: np.ndarray
    weights: np.ndarray
    creep: CreepParams | None = None

    kind = "pi"

    def __post_init__(self):
        _freeze(self, "thresholds", "weights")

    def __len__(self) -> int:
        return int(self.thresholds.size)

    def __eq__(self, other):
        if not isinstance(other, PIParams) or isinstance(other, APIParams) != isinstance(self, APIParams):
            return NotImplemented
        return _same_fields(self, other, ("thresholds", "weights", "creep"))

    __hash__ = None

    @property
    def size(self) -> int:
        """Number of parameters of the hysteresis part (hysterons)."""
        return len(self)


@dataclass(frozen=True, eq=False)
class APIParams:
    """Asymmetric PI: a classical PI plus sum_{p=2..P} a_p u^p (``poly`` = [a_2, .., a_P], P <= 4)."""

    thresholds: np.ndarray
    weights: np.ndarray
    poly: np.ndarray
    creep: CreepParams | None = None

    kind = "api"

    def __post_init__(self):
        _freeze(self, "thresholds", "weights", "poly")

    def __len__(self) -> int:
        return int(self.thresholds.size)

    def __eq__(self, other):
        if not isinstance(other, APIParams):
            return NotImplemented
        return _same_fields(self, other, ("thresholds", "weights", "poly", "creep"))

    __hash__ = None

    @property
    def size(self) -> int:
        return len(self) + int(self.poly.size)


@dataclass(frozen=True, eq=False)
class PreisachParams:
    """Discrete Preisach model: N + 1 strictly increasing edges [V], weights mu_ij in the order
    i = 0..N-1, j = 0..i (length N (N + 1) / 2, any sign) [um], and the reversible part
    ``linear`` a_1 [um/V] (g += a_1 u; 0 by default)."""

    edges: np.ndarray
    weights: np.ndarray
    creep: CreepParams | None = None
    linear: float = 0.0

    kind = "preisach"

    def __post_init__(self):
        _freeze(self, "edges", "weights")
        object.__setattr__(self, "linear", float(self.linear))

    @property
    def cells(self) -> int:
        return int(self.edges.size - 1)

    def __len__(self) -> int:
        return self.cells

    def __eq__(self, other):
        if not isinstance(other, PreisachParams):
            return NotImplemented
        if type(self) is not type(other):
            return False
        return _same_fields(self, other, ("edges", "weights", "linear", "creep"))

    __hash__ = None

    @property
    def size(self) -> int:
        return int(self.weights.size) + (self.linear != 0.0)


@dataclass(frozen=True, eq=False)
class EverettParams(PreisachParams):
    """Continuous Preisach model (docs/hysteresis.md, "everett"): the fields of :class:`PreisachParams`
    (edges [V], weights mu_ij = the mass of cell (i, j) [um], linear a_1 [um/V], creep), each cell's
    mass spread uniformly over its area, so that the output is continuous in u."""

    kind = "everett"


HYSTERESIS_TYPES = (PIParams, APIParams, PreisachParams)  #: (EverettParams is a PreisachParams)


def is_classical_pi(p) -> bool:
    """True for a classical PI without creep (what the compiled core of version 1 runs)."""
    return type(p) is PIParams and p.creep is None


def _check_thresholds_weights(r, w, src, path):
    if r.ndim != 1 or w.ndim != 1:
        raise field_error(src, path, "wrong shape: thresholds and weights must be 1-D")
    if r.size == 0:
        raise field_error(src, f"{path}.thresholds", "empty PI (at least one hysteron is needed)")
    if w.size == 0:
        raise field_error(src, f"{path}.weights", "empty PI (at least one hysteron is needed)")
    if r.size != w.size:
        raise field_error(src, path, f"thresholds ({r.size}) and weights ({w.size}) differ in length")
    if r.size > MAX_HYSTERONS:
        raise field_error(src, f"{path}.thresholds", f"{r.size} hysterons: at most {MAX_HYSTERONS}")
    finite(r, src, f"{path}.thresholds")
    finite(w, src, f"{path}.weights")
    neg = np.flatnonzero(r < 0.0)
    if neg.size:
        raise field_error(src, f"{path}.thresholds[{neg[0]}]", f"negative threshold {float(r[neg[0]])!r}")
    dec = np.flatnonzero(np.diff(r) <= 0.0)
    if dec.size:
        i = int(dec[0]) + 1
        raise field_error(src, f"{path}.thresholds[{i}]",
                   f"thresholds must be strictly increasing ({float(r[i - 1])!r} then {float(r[i])!r})")
    if np.any(w > 0.0) and np.any(w < 0.0):
        i = int(np.flatnonzero(np.sign(w) == -np.sign(w[np.flatnonzero(w)[0]]))[0])
        raise field_error(src, f"{path}.weights[{i}]",
                   f"weight {float(w[i])!r} has the opposite sign to the first non-zero weight (mixed signs): "
                   "weights must be all >= 0, or all <= 0 for a transfer with a negative static gain")


def check_params(p, src: str = "<hysteresis>", path: str = "hysteresis") -> None:
    """Validate a parameter object (raises ModelError naming ``src: path``)."""
    if isinstance(p, (PIParams, APIParams)):
        _check_thresholds_weights(p.thresholds, p.weights, src, path)
        if isinstance(p, APIParams):
            if p.poly.ndim != 1 or p.poly.size > MAX_POLY:
                raise field_error(src, f"{path}.poly", f"at most {MAX_POLY} coefficients (a_2..a_4), got {p.poly.size}")
            finite(p.poly, src, f"{path}.poly")
    elif isinstance(p, PreisachParams):
        e, w = p.edges, p.weights
        if e.ndim != 1 or e.size < 2:
            raise field_error(src, f"{path}.edges", "at least 2 edges (1 cell) are needed")
        if e.size - 1 > MAX_CELLS:
            raise field_error(src, f"{path}.edges", f"{e.size - 1} cells: at most {MAX_CELLS} ({e.size} edges)")
        finite(e, src, f"{path}.edges")
        dec = np.flatnonzero(np.diff(e) <= 0.0)
        if dec.size:
            i = int(dec[0]) + 1
            raise field_error(src, f"{path}.edges[{i}]",
                       f"edges must be strictly increasing ({float(e[i - 1])!r} then {float(e[i])!r})")
        n = e.size - 1
        if w.ndim != 1 or w.size != n * (n + 1) // 2:
            raise field_error(src, f"{path}.weights", f"{n} cells need N (N + 1) / 2 = {n * (n + 1) // 2} weights "
                       f"(rows i = 0..N-1, j = 0..i), got {w.size}")
        finite(w, src, f"{path}.weights")
        if not math.isfinite(p.linear):
            raise field_error(src, f"{path}.linear", f"non-finite number ({p.linear!r})")
    else:
        raise field_error(src, path, f"expected hysteresis parameters, got {type(p).__name__}")
    c = p.creep
    if c is not None:
        if not isinstance(c, CreepParams):
            raise field_error(src, f"{path}.creep", f"expected CreepParams, got {type(c).__name__}")
        tau, g = c.time_constants, c.gains
        if tau.ndim != 1 or tau.size == 0 or tau.size > MAX_CREEP_MODES:
            raise field_error(src, f"{path}.creep.time_constants",
                       f"1 to {MAX_CREEP_MODES} time constants, got {tau.size}")
        if g.ndim != 1 or g.size != tau.size:
            raise field_error(src, f"{path}.creep", f"time_constants ({tau.size}) and gains ({g.size}) differ in length")
        finite(tau, src, f"{path}.creep.time_constants")
        finite(g, src, f"{path}.creep.gains")
        bad = np.flatnonzero(tau <= 0.0)
        if bad.size:
            raise field_error(src, f"{path}.creep.time_constants[{bad[0]}]", f"must be > 0, got {float(tau[bad[0]])!r}")
        if not c.static_factor != 0.0:
            raise field_error(src, f"{path}.creep.gains", "1 + sum(gains) is 0: the transfer would have no static gain")
    _check_range(p, src, path)


def output_bound(p) -> float:
    """An upper bound of |Gamma(U)| [um] over every input history with |U| <= INPUT_LIMIT (a play
    operator's output never exceeds the largest |U| it saw), creep included; inf when it overflows."""
    with np.errstate(over="ignore", invalid="ignore"):
        if isinstance(p, (PIParams, APIParams)):
            b = float(np.sum(np.abs(p.weights))) * INPUT_LIMIT
            if isinstance(p, APIParams):
                powers = INPUT_LIMIT ** np.arange(2, p.poly.size + 2, dtype=np.float64)
                b += float(np.sum(np.abs(p.poly) * powers))
        else:
            b = float(np.sum(np.abs(p.weights))) + abs(p.linear) * INPUT_LIMIT
        if p.creep is not None:
            b *= 1.0 + float(np.sum(np.abs(p.creep.gains)))
    return b if math.isfinite(b) else math.inf


def _check_range(p, src, path) -> None:
    """Thresholds and edges within +-MODEL_VOLTAGE_LIMIT, Everett cells wide enough to divide by, and
    the output within MODEL_OUTPUT_LIMIT: values whose products overflow are refused here, at load, not
    left to become inf or NaN at run time."""
    volts, name = (p.thresholds, "thresholds") if isinstance(p, (PIParams, APIParams)) else (p.edges, "edges")
    big = np.flatnonzero(np.abs(volts) > MODEL_VOLTAGE_LIMIT)
    if big.size:
        raise field_error(src, f"{path}.{name}[{big[0]}]", f"{float(volts[big[0]])!r} V is beyond "
                          f"+-{MODEL_VOLTAGE_LIMIT:g} V")
    if isinstance(p, EverettParams):
        scale = np.maximum(1.0, np.maximum(np.abs(volts[:-1]), np.abs(volts[1:])))
        narrow = np.flatnonzero(np.diff(volts) < 1e-12 * scale)
        if narrow.size:
            i = int(narrow[0])
            raise field_error(src, f"{path}.edges[{i + 1}]", f"cell {i} from {float(volts[i])!r} to "
                              f"{float(volts[i + 1])!r} V is narrower than 1e-12 of its edges")
    b = output_bound(p)
    if not b <= MODEL_OUTPUT_LIMIT:
        what = "weights" + (", poly" if isinstance(p, APIParams) else "") + \
            (", linear" if isinstance(p, (PreisachParams, EverettParams)) else "") + \
            (", creep gains" if p.creep is not None else "")
        raise field_error(src, path, f"the output would reach {b:.3g} um at |U| = {INPUT_LIMIT:g} V, beyond "
                          f"{MODEL_OUTPUT_LIMIT:g} um (its {what} are out of any piezo's range; the "
                          "products of the plant and observer would overflow)")
    tau = p.creep.time_constants if p.creep is not None else np.zeros(0)
    small = np.flatnonzero(tau < 1e-12)
    if small.size:
        raise field_error(src, f"{path}.creep.time_constants[{small[0]}]",
                          f"{float(tau[small[0]])!r} s is below 1e-12 s")


_KEYS = {"pi": ("thresholds", "weights"), "api": ("thresholds", "weights", "poly"),
         "preisach": ("edges", "weights"), "everett": ("edges", "weights")}
_OPTIONAL = {"pi": (), "api": (), "preisach": ("linear",), "everett": ("linear",)}


def _check_lengths(d, kind, src, path) -> None:
    """The sizes of a section's lists bounded before they are converted (a file of 16 MiB can hold 8 M
    numbers): hysterons at most MAX_HYSTERONS, cells at most MAX_CELLS, weights as many as the cells
    need."""
    def length(key):
        x = d.get(key)
        return len(x) if isinstance(x, (list, tuple)) else None

    if kind in ("pi", "api"):
        n = length("thresholds")
        if n is not None and n > MAX_HYSTERONS:
            raise field_error(src, f"{path}.thresholds", f"{n} hysterons: at most {MAX_HYSTERONS}")
    else:
        n = length("edges")
        if n is not None and n - 1 > MAX_CELLS:
            raise field_error(src, f"{path}.edges", f"{n - 1} cells: at most {MAX_CELLS} ({n} edges)")
    w = length("weights")
    if w is not None and w > max(MAX_HYSTERONS, MAX_CELLS * (MAX_CELLS + 1) // 2):
        raise field_error(src, f"{path}.weights", f"{w} weights: more than any operator may have")


def parse_hysteresis(d: Mapping[str, Any], src: str = "<dict>", path: str = "hysteresis",
                     version: int = 2):
    """Parameter object from a model-file dictionary (version 1: {"thresholds", "weights"} = pi)."""
    as_object(d, src, path)
    if version == 1:
        kind = "pi"
        allowed = ("thresholds", "weights")
    elif "kind" not in d:  # version 2 without a kind: the version 1 object (a classical PI), creep allowed
        kind = "pi"
        allowed = ("thresholds", "weights", "creep")
    else:
        kind = d["kind"]
        if kind not in KINDS:
            raise field_error(src, f"{path}.kind", f"unknown kind {kind!r} (expected one of {', '.join(KINDS)})")
        allowed = ("kind", "creep") + _KEYS[kind] + _OPTIONAL[kind]
    for k in d:
        if k not in allowed:
            raise field_error(src, f"{path}.{k}", f"unexpected key for kind {kind!r} (expected {', '.join(allowed)})")
    creep = None
    if "creep" in d:
        c = d["creep"]
        tau = vector(get_key(c, "time_constants", src, f"{path}.creep"), src, f"{path}.creep.time_constants")
        gains = vector(get_key(c, "gains", src, f"{path}.creep"), src, f"{path}.creep.gains")
        for k in c:
            if k not in ("time_constants", "gains"):
                raise field_error(src, f"{path}.creep.{k}", "unexpected key (expected time_constants, gains)")
        creep = CreepParams(tau, gains)
    _check_lengths(d, kind, src, path)
    vals = {k: vector(get_key(d, k, src, path), src, f"{path}.{k}") for k in _KEYS[kind]}
    for k in _OPTIONAL[kind]:
        if k in d:
            vals[k] = number(d[k], src, f"{path}.{k}")
    cls = {"pi": PIParams, "api": APIParams, "preisach": PreisachParams, "everett": EverettParams}[kind]
    p = cls(**vals, creep=creep)
    check_params(p, src, path)
    return p


def parse_hysteresis_section(section, src: str = "<dict>", path: str = "hysteresis", version: int = 2) -> dict:
    """{key: parameter object} for key in TRANSFERS from a ``hysteresis`` section: each entry a
    model-file dictionary (see :func:`parse_hysteresis`) or a parameter object (validated)."""
    section = as_object(section, src, path)
    only_transfer_keys(section, src, path)
    out = {}
    for key in TRANSFERS:
        entry = get_key(section, key, src, path)
        if isinstance(entry, HYSTERESIS_TYPES):
            check_params(entry, src, f"{path}.{key}")
            out[key] = entry
        else:
            out[key] = parse_hysteresis(entry, src, f"{path}.{key}", version=version)
    return out


def hysteresis_to_dict(p, version: int = 2) -> dict:
    """The model-file dictionary of a parameter object (version 1: a classical PI without "kind")."""
    if version == 1:
        if not is_classical_pi(p):
            raise ModelError(f"a {p.kind} operator{' with creep' if p.creep is not None else ''} needs a "
                             "version 2 model file")
        return {"thresholds": p.thresholds.tolist(), "weights": p.weights.tolist()}
    d: dict[str, Any] = {"kind": p.kind}
    for k in _KEYS[p.kind]:
        d[k] = getattr(p, k).tolist()
    if isinstance(p, PreisachParams) and p.linear != 0.0:
        d["linear"] = p.linear
    if p.creep is not None:
        d["creep"] = p.creep.to_dict()
    return d


def scaled(p, gain: float):
    """The operator with its output multiplied by ``gain`` (DC normalisation: weights, poly and Preisach
    weights scaled; creep gains are relative and stay). A product that overflows is inf, refused by
    :func:`check_params` (which names the key)."""
    with np.errstate(over="ignore", invalid="ignore"):
        return _scaled(p, gain)


def _scaled(p, gain: float):
    if isinstance(p, APIParams):
        return APIParams(p.thresholds, p.weights * gain, p.poly * gain, p.creep)
    if isinstance(p, PIParams):
        return PIParams(p.thresholds, p.weights * gain, p.creep)
    if isinstance(p, PreisachParams):
        return type(p)(p.edges, p.weights * gain, p.creep, p.linear * gain)
    raise ModelError(f"scaled: expected hysteresis parameters, got {type(p).__name__}")

