"""The 2-DoF piezo model (paper Eq. 1-8) as dataclasses, and the model file (JSON) with validation.

Model file, version 1 (units fixed: s, V, um, mN, um/mN)::

    {"format": "piezo_uio.model", "version": 1, "sample_time": 5e-05,
     "units": {"time": "s", "voltage": "V", "displacement": "um", "force": "mN",
               "compliance": "um/mN"},
     "dynamics": {"yy": {"num": [...], "den": [...]}, "yz": ..., "zy": ..., "zz": ...},
     "compliance": [[s_yy, s_yz], [s_zy, s_zz]],
     "hysteresis": {"yy": {"thresholds": [...], "weights": [...]}, "yz": ..., "zy": ..., "zz": ...},
     ... any other key (metadata, reports): kept verbatim ...}

Version 2 (``docs/hysteresis.md``): every ``hysteresis.ij`` carries a ``"kind"`` ("pi", "api",
"preisach", "everett") and optionally ``"creep"``; the file may carry ``"voltage_range": {"Uy": [min, max],
"Uz": [min, max]}`` (V, the range the model was calibrated on). Version 1 files load as classical PI
without creep. :meth:`Model.save` writes version 1 when a version 1 file can hold the model (every
Gamma a classical PI without creep, no voltage range) and version 2 otherwise, so that files of the
old form stay readable by older tools.

Key ``ij`` is output i (y, z) driven by input j (Uy / Fy, Uz / Fz); num/den are continuous-time,
descending powers of s. Every error is a :class:`~piezo_uio.errors.ModelError` whose message names the
file and the key path, e.g. ``model.json: dynamics.zy.den: unstable: ...``.

Rules checked on load:

* each D_ij is strictly proper (deg num < deg den: the plant has no feed-through), has a non-zero
  leading den coefficient, is stable (every pole has a negative real part) and has a finite, non-zero
  DC gain D_ij(0);
* each PI has one or more hysterons, thresholds >= 0 and strictly increasing, as many weights as
  thresholds, and weights of one sign: all >= 0, or all <= 0. **A PI negative as a whole is how a
  transfer with a negative static gain is written** (the cross transfers of the paper model): the
  dynamics keep unit DC gain and Gamma carries the sign. A mixed-sign PI is rejected.

Normalisation (paper, Sec. 2: D_ij(0) = 1, the static gain lives in Gamma). A D_ij whose DC gain g
differs from 1 by more than 1e-9 (relative) is divided by g, and g is multiplied into the weights of
the operator of the same transfer (every weight, every ``poly`` coefficient and every Preisach weight;
creep gains are relative and are not scaled), so that the voltage-to-displacement behaviour is unchanged. The compliance
is not rescaled: s_p is a physical compliance in um/mN (the static deflection per unit tip force), which
is only meaningful with D_ij(0) = 1, so the force path -s_ij D_ij F always uses the normalised D_ij
(as in the paper, where D(0) = 1 and the static gains are in Gamma). The gains folded
in are returned in ``Model.metadata["normalisation"] = {key: g}`` and logged (logger
``piezo_uio.model.model``, level INFO). That entry is a note about *this* load: it is not written by
:meth:`Model.save` (the saved file is already normalised) and is ignored by model equality; a
"normalisation" key in a file is replaced by the note of the load.

``Model.name`` is a display label (the file's stem, or "paper"); it is not stored in the file and not
compared by ``==``.
"""

from __future__ import annotations

import copy
import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from piezo_uio.errors import ModelError
from piezo_uio.files.atomic import AtomicWriter
from piezo_uio.hysteresis.operators import (  # (the shared validation helpers)
    APIParams,
    CreepParams,
    PIParams,
    PreisachParams,
    _err,
    _number,
    _vector,
    check_params,
    hysteresis_to_dict,
    is_classical_pi,
    parse_hysteresis,
    scaled,
)

__all__ = [
    "TRANSFERS",
    "UNITS",
    "FORMAT",
    "VERSION",
    "Transfer",
    "PIParams",
    "APIParams",
    "PreisachParams",
    "CreepParams",
    "HYSTERESIS_TYPES",
    "Model",
    "input_index",
    "output_index",
    "load_model",
]

log = logging.getLogger(__name__)

TRANSFERS = ("yy", "yz", "zy", "zz")
FORMAT = "piezo_uio.model"
VERSION = 2  #: the newest version read and written; version 1 files still load
VERSIONS = (1, 2)
HYSTERESIS_TYPES = (PIParams, APIParams, PreisachParams)
UNITS = {"time": "s", "voltage": "V", "displacement": "um", "force": "mN", "compliance": "um/mN"}
_RESERVED = ("format", "version", "sample_time", "units", "dynamics", "compliance", "hysteresis",
             "voltage_range")
_NOTE = "normalisation"
_DC_TOL = 1e-9  # relative DC-gain tolerance of "already normalised"
_STABILITY_MARGIN = 1e-9  # Re(p) must be < -1e-9 |p|: np.roots is accurate far beyond that


def input_index(key: str) -> int:
    """Input index j of transfer key ij (y -> 0, z -> 1)."""
    if key not in TRANSFERS:
        raise ModelError(f"unknown transfer key {key!r} (expected one of {', '.join(TRANSFERS)})")
    return 0 if key[1] == "y" else 1


def output_index(key: str) -> int:
    """Output index i of transfer key ij (y -> 0, z -> 1)."""
    if key not in TRANSFERS:
        raise ModelError(f"unknown transfer key {key!r} (expected one of {', '.join(TRANSFERS)})")
    return 0 if key[0] == "y" else 1


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Transfer:
    """A continuous transfer function num(s)/den(s), descending powers of s (float64, read-only)."""

    num: np.ndarray
    den: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "num", _frozen(np.atleast_1d(self.num)))
        object.__setattr__(self, "den", _frozen(np.atleast_1d(self.den)))

    @property
    def order(self) -> int:
        return int(self.den.size - 1)

    @property
    def dc_gain(self) -> float:
        """D(0) = num[-1] / den[-1]."""
        return float(self.num[-1] / self.den[-1])

    def poles(self) -> np.ndarray:
        return np.roots(self.den)

    def zeros(self) -> np.ndarray:
        return np.roots(self.num)

    def __call__(self, s):
        """Frequency response D(s) for complex s (e.g. 2j pi f)."""
        return np.polyval(self.num, s) / np.polyval(self.den, s)

    def __eq__(self, other):
        if not isinstance(other, Transfer):
            return NotImplemented
        return np.array_equal(self.num, other.num) and np.array_equal(self.den, other.den)

    __hash__ = None


# --------------------------------------------------------------------------------------------------
# Parsing helpers: each error names the source and the key path
# --------------------------------------------------------------------------------------------------


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _obj(x, src, path) -> Mapping:
    if not isinstance(x, Mapping):
        raise _err(src, path or "top level", f"expected a JSON object, got {type(x).__name__}")
    return x


def _get(d, key, src, path):
    d = _obj(d, src, path)
    if key not in d:
        raise _err(src, _join(path, key), "missing key")
    return d[key]


def _matrix22(x, src, path) -> np.ndarray:
    if isinstance(x, np.ndarray):
        x = x.tolist()
    if not isinstance(x, (list, tuple)) or len(x) != 2:
        raise _err(src, path, "wrong shape: expected [[s_yy, s_yz], [s_zy, s_zz]] (2 x 2)")
    rows = []
    for i, row in enumerate(x):
        v = _vector(row, src, f"{path}[{i}]")
        if v.size != 2:
            raise _err(src, f"{path}[{i}]", f"wrong shape: expected 2 numbers, got {v.size}")
        rows.append(v)
    return np.array(rows)


def _keys_exact(d, src, path):
    for k in d:
        if k not in TRANSFERS:
            raise _err(src, _join(path, str(k)), f"unexpected key (expected {', '.join(TRANSFERS)})")


# --------------------------------------------------------------------------------------------------
# Semantic checks (shared by file parsing and the dataclass constructor)
# --------------------------------------------------------------------------------------------------


def _check_transfer(tr: Transfer, src: str, path: str) -> Transfer:
    num = np.trim_zeros(tr.num, "f")
    den = tr.den
    if den.size == 0:
        raise _err(src, f"{path}.den", "empty polynomial")
    if den[0] == 0.0:
        raise _err(src, f"{path}.den", "leading coefficient den[0] is 0")
    if num.size == 0:
        raise _err(src, f"{path}.num", "DC gain D(0) is 0 (num is zero): cannot normalise")
    if num.size >= den.size:
        raise _err(
            src,
            path,
            f"improper: deg num ({num.size - 1}) >= deg den ({den.size - 1}); D_ij must be strictly "
            "proper (the plant has no feed-through)",
        )
    if den[-1] == 0.0:
        raise _err(src, f"{path}.den", "DC gain D(0) is infinite (den[-1] = 0: a pole at s = 0)")
    if num[-1] == 0.0:
        raise _err(src, f"{path}.num", "DC gain D(0) is 0 (num[-1] = 0: a zero at s = 0)")
    gain = num[-1] / den[-1]
    if not math.isfinite(gain) or gain == 0.0:
        raise _err(src, path, f"DC gain D(0) = {float(gain)!r} is not a finite non-zero number")
    poles = np.roots(den)
    if not np.all(np.isfinite(poles)):
        raise _err(src, f"{path}.den", "cannot compute the poles")
    for p in poles:
        if p.real >= -_STABILITY_MARGIN * abs(p):
            raise _err(
                src, f"{path}.den", f"unstable: pole at {complex(p):.6g} rad/s has real part >= 0"
            )
    return Transfer(num, den)


def _check_pi(pi, src: str, path: str) -> None:
    """Any hysteresis kind (see :mod:`piezo_uio.hysteresis.operators`)."""
    check_params(pi, src, path)


def _voltage_range(x, src, path) -> dict:
    d = _obj(x, src, path)
    out = {}
    for k in d:
        if k not in ("Uy", "Uz"):
            raise _err(src, _join(path, str(k)), "unexpected key (expected Uy, Uz)")
    for k in ("Uy", "Uz"):
        v = _vector(_get(d, k, src, path), src, f"{path}.{k}")
        if v.size != 2:
            raise _err(src, f"{path}.{k}", f"wrong shape: expected [min, max] (V), got {v.size} numbers")
        if not v[0] <= v[1]:
            raise _err(src, f"{path}.{k}", f"min {float(v[0])!r} > max {float(v[1])!r}")
        out[k] = (float(v[0]), float(v[1]))
    return out


def _is_normalised(tr: Transfer) -> bool:
    return abs(tr.dc_gain - 1.0) <= _DC_TOL


# --------------------------------------------------------------------------------------------------
# The model
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Model:
    """The plant of Eq. 1: delta = Gamma(U) o D(s) - (s_p o D(s)) F, D normalised (D_ij(0) = 1).

    sample_time  [s]
    dynamics     {key: Transfer} for key in TRANSFERS, each with unit DC gain
    compliance   (2, 2) [um/mN]  [[s_yy, s_yz], [s_zy, s_zz]]
    hysteresis   {key: PIParams | APIParams | PreisachParams} for key in TRANSFERS (Gamma_ij, static
                 gain included, optional creep) [um per V]; see :mod:`piezo_uio.hysteresis.operators`
    metadata     every other top-level key of the file, kept verbatim (plus the "normalisation" note)
    name         display label (not stored, not compared)

    The constructor checks everything a file load checks and that every D_ij has unit DC gain; use
    :meth:`from_dict` (or :meth:`build`) to normalise a model whose D has other DC gains.
    """

    sample_time: float
    dynamics: dict
    compliance: np.ndarray
    hysteresis: dict
    metadata: dict = field(default_factory=dict)
    name: str = ""
    voltage_range: dict | None = None  #: {"Uy": (min, max), "Uz": (min, max)} [V] calibrated on, or None

    def __post_init__(self):
        src = self.name or "<model>"
        ts = _number(self.sample_time, src, "sample_time")
        if ts <= 0.0:
            raise _err(src, "sample_time", f"must be > 0, got {ts!r}")
        object.__setattr__(self, "sample_time", ts)
        dyn, hyst = {}, {}
        for part, store, cls in (("dynamics", dyn, (Transfer,)), ("hysteresis", hyst, HYSTERESIS_TYPES)):
            given = _obj(getattr(self, part), src, part)
            _keys_exact(given, src, part)
            for key in TRANSFERS:
                if key not in given:
                    raise _err(src, f"{part}.{key}", "missing key")
                if not isinstance(given[key], cls):
                    raise _err(src, f"{part}.{key}", f"expected a {' or '.join(c.__name__ for c in cls)}")
                store[key] = given[key]
        for key in TRANSFERS:
            dyn[key] = _check_transfer(dyn[key], src, f"dynamics.{key}")
            if not _is_normalised(dyn[key]):
                raise _err(
                    src,
                    f"dynamics.{key}",
                    f"DC gain {dyn[key].dc_gain!r} is not 1: use Model.from_dict/Model.build to "
                    "normalise (the gain is folded into the PI weights)",
                )
            _check_pi(hyst[key], src, f"hysteresis.{key}")
        object.__setattr__(self, "dynamics", dyn)
        object.__setattr__(self, "hysteresis", hyst)
        c = _matrix22(self.compliance, src, "compliance")
        c.setflags(write=False)
        object.__setattr__(self, "compliance", c)
        meta = dict(_obj(self.metadata, src, "metadata"))
        for k in meta:
            if k in _RESERVED:
                raise _err(src, f"metadata.{k}", "reserved key (a model-file field)")
        object.__setattr__(self, "metadata", meta)
        if self.voltage_range is not None:
            object.__setattr__(self, "voltage_range",
                               _voltage_range(self.voltage_range, src, "voltage_range"))

    @property
    def is_classical_pi(self) -> bool:
        """Every Gamma_ij a classical PI without creep (what a version 1 file holds)."""
        return all(is_classical_pi(self.hysteresis[k]) for k in TRANSFERS)

    @property
    def file_version(self) -> int:
        """The version :meth:`to_dict` writes: 1 when a version 1 file can hold the model (classical PI,
        no creep, no voltage range), else 2."""
        return 1 if self.is_classical_pi and self.voltage_range is None else 2

    def hysteresis_kinds(self) -> dict:
        """{key: "pi" | "api" | "preisach" | "everett" (+ "+creep")}."""
        return {k: self.hysteresis[k].kind + ("+creep" if self.hysteresis[k].creep is not None else "")
                for k in TRANSFERS}

    # ---------------------------------------------------------------------------------------------
    @property
    def force_input_matrix(self) -> np.ndarray:
        """E (4, 2): v = g + E F, E = [[-s_yy, 0], [0, -s_yz], [-s_zy, 0], [0, -s_zz]]."""
        e = np.zeros((4, 2))
        s = self.compliance
        for t, key in enumerate(TRANSFERS):
            e[t, input_index(key)] = -s[output_index(key), input_index(key)]
        return e

    @staticmethod
    def input_index(key: str) -> int:
        """Input index j of transfer key ij (y -> 0, z -> 1)."""
        return input_index(key)

    @property
    def order(self) -> int:
        """Total number of continuous states (sum of the orders of the four D_ij)."""
        return sum(self.dynamics[k].order for k in TRANSFERS)

    @property
    def normalisation(self) -> dict:
        """{key: DC gain folded into Gamma} for this load (empty when the D were already normalised)."""
        return dict(self.metadata.get(_NOTE, {}))

    # ---------------------------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str = "<dict>", name: str = "") -> "Model":
        """Validate and normalise a model-file dictionary (see the module docstring for the rules)."""
        src = source
        d = _obj(d, src, "")
        fmt = _get(d, "format", src, "")
        if fmt != FORMAT:
            raise _err(src, "format", f"expected {FORMAT!r}, got {fmt!r} (not a piezo_uio model file)")
        ver = _get(d, "version", src, "")
        if isinstance(ver, bool) or not isinstance(ver, int) or ver not in VERSIONS:
            raise _err(src, "version", f"unsupported version {ver!r} (this piezo_uio reads "
                       f"{', '.join(map(str, VERSIONS))})")
        ts = _number(_get(d, "sample_time", src, ""), src, "sample_time")
        if ts <= 0.0:
            raise _err(src, "sample_time", f"must be > 0, got {ts!r}")
        units = _obj(_get(d, "units", src, ""), src, "units")
        for k, v in UNITS.items():
            got = _get(units, k, src, "units")
            if got != v:
                raise _err(
                    src, f"units.{k}", f"expected {v!r}, got {got!r} (piezo_uio works in s, V, um, mN)"
                )
        for k in units:
            if k not in UNITS:
                raise _err(src, f"units.{k}", "unexpected unit key")

        dyn_d = _obj(_get(d, "dynamics", src, ""), src, "dynamics")
        _keys_exact(dyn_d, src, "dynamics")
        dynamics = {}
        for key in TRANSFERS:
            path = f"dynamics.{key}"
            tr = _get(dyn_d, key, src, "dynamics")
            num = _vector(_get(tr, "num", src, path), src, f"{path}.num")
            den = _vector(_get(tr, "den", src, path), src, f"{path}.den")
            dynamics[key] = _check_transfer(Transfer(num, den), src, path)

        compliance = _matrix22(_get(d, "compliance", src, ""), src, "compliance")

        hyst_d = _obj(_get(d, "hysteresis", src, ""), src, "hysteresis")
        _keys_exact(hyst_d, src, "hysteresis")
        hysteresis = {}
        for key in TRANSFERS:
            path = f"hysteresis.{key}"
            hysteresis[key] = parse_hysteresis(_get(hyst_d, key, src, "hysteresis"), src, path, version=ver)
        vrange = None
        if "voltage_range" in d:
            if ver < 2:
                raise _err(src, "voltage_range", "needs a version 2 model file")
            vrange = _voltage_range(d["voltage_range"], src, "voltage_range")

        # normalisation: D_ij / g, Gamma_ij * g
        note = {}
        for key in TRANSFERS:
            tr = dynamics[key]
            if not _is_normalised(tr):
                g = tr.dc_gain
                note[key] = g
                dynamics[key] = Transfer(tr.num / g, tr.den)
                hysteresis[key] = scaled(hysteresis[key], g)
                log.info(
                    "%s: dynamics.%s: DC gain %.6g normalised to 1 and folded into "
                    "hysteresis.%s (weights, poly; creep gains are relative)",
                    src,
                    key,
                    g,
                    key,
                )
        for key in TRANSFERS:
            _check_pi(hysteresis[key], src, f"hysteresis.{key}")

        metadata = {k: copy.deepcopy(v) for k, v in d.items() if k not in _RESERVED and k != _NOTE}
        if note:
            metadata[_NOTE] = note
        return cls(
            sample_time=ts,
            dynamics=dynamics,
            compliance=compliance,
            hysteresis=hysteresis,
            metadata=metadata,
            name=name,
            voltage_range=vrange,
        )

    @classmethod
    def build(
        cls,
        sample_time: float,
        dynamics: Mapping[str, tuple],
        compliance,
        hysteresis: Mapping[str, tuple],
        metadata: Mapping[str, Any] | None = None,
        name: str = "",
        voltage_range: Mapping[str, Any] | None = None,
    ) -> "Model":
        """Model from python values: dynamics {key: (num, den)}, hysteresis {key: (thresholds,
        weights)} (a classical PI) or {key: a parameter object of piezo_uio.hysteresis.operators, or its
        model-file dict}; validated and normalised exactly like a file."""

        def hyst(v):
            if isinstance(v, HYSTERESIS_TYPES):
                return hysteresis_to_dict(v)
            if isinstance(v, Mapping):
                return dict(v) if "kind" in v else {"kind": "pi", **v}
            return {"kind": "pi", "thresholds": list(v[0]), "weights": list(v[1])}

        d = {
            "format": FORMAT,
            "version": 2,
            "sample_time": sample_time,
            "units": dict(UNITS),
            "dynamics": {k: {"num": list(v[0]), "den": list(v[1])} for k, v in dynamics.items()},
            "compliance": np.asarray(compliance, dtype=float).tolist(),
            "hysteresis": {k: hyst(v) for k, v in hysteresis.items()},
        }
        if voltage_range is not None:
            d["voltage_range"] = {k: list(v) for k, v in voltage_range.items()}
        d.update(metadata or {})
        return cls.from_dict(d, source=name or "<model>", name=name)

    def to_dict(self) -> dict:
        """The model-file dictionary (JSON-ready; the "normalisation" note is not included)."""
        ver = self.file_version
        d = {
            "format": FORMAT,
            "version": ver,
            "sample_time": self.sample_time,
            "units": dict(UNITS),
            "dynamics": {
                k: {"num": self.dynamics[k].num.tolist(), "den": self.dynamics[k].den.tolist()}
                for k in TRANSFERS
            },
            "compliance": self.compliance.tolist(),
            "hysteresis": {k: hysteresis_to_dict(self.hysteresis[k], ver) for k in TRANSFERS},
        }
        if self.voltage_range is not None:
            d["voltage_range"] = {k: list(v) for k, v in self.voltage_range.items()}
        for k, v in self.metadata.items():
            if k != _NOTE:
                d[k] = copy.deepcopy(v)
        return d

    def __eq__(self, other):
        if not isinstance(other, Model):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    __hash__ = None

    # ---------------------------------------------------------------------------------------------
    @classmethod
    def load(cls, path) -> "Model":
        """Read and validate a model file (errors name the file, and the key or line/column)."""
        from piezo_uio.files.jsonfile import load_json

        src = str(path)
        d = load_json(path, ModelError, "model file")  # (no content gives a traceback: jsonfile)
        return cls.from_dict(d, source=src, name=Path(path).stem)

    def save(self, path) -> None:
        """Write the model file atomically (temporary file in the same directory, then os.replace).

        On any failure (a metadata value JSON cannot represent, a write error) the target is left as
        it was and no temporary file remains.
        """
        path = Path(path)
        src = str(path)
        try:
            text = json.dumps(self.to_dict(), indent=1, allow_nan=False) + "\n"
        except (TypeError, ValueError) as e:
            raise ModelError(f"{src}: cannot save: {e}") from None
        with AtomicWriter(path, "w", error=ModelError, verb="save", fsync=True) as f:
            f.write(text)


def load_model(spec) -> Model:
    """A model from a file path, or the built-in model for the string "paper" (a Model passes through).

    "paper" always means the built-in model; write ./paper to load a file of that name.
    """
    if isinstance(spec, Model):
        return spec
    if isinstance(spec, str) and spec == "paper":
        from piezo_uio.model.paper import paper_model

        return paper_model()
    return Model.load(spec)
