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

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from piezo_uio.errors import ModelError
from piezo_uio.files.atomic import AtomicWriter
from piezo_uio.files.jsonfile import copy_json, readable_text
from piezo_uio.limits import MAX_TRANSFER_ORDER
from piezo_uio.model.conventions import DC_GAIN_TOLERANCE, TRANSFERS, UNITS, force_input_matrix
from piezo_uio.model.fields import (
    as_object,
    field_error,
    frozen_array,
    get_key,
    join_path,
    number,
    only_transfer_keys,
    vector,
)
from piezo_uio.model.hysteresis_params import (
    HYSTERESIS_TYPES,
    APIParams,
    CreepParams,
    PIParams,
    PreisachParams,
    check_params,
    hysteresis_to_dict,
    is_classical_pi,
    parse_hysteresis_section,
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
]

log = logging.getLogger(__name__)

FORMAT = "piezo_uio.model"
VERSION = 2  #: the newest version read and written; version 1 files still load
VERSIONS = (1, 2)
_RESERVED = ("format", "version", "sample_time", "units", "dynamics", "compliance", "hysteresis",
             "voltage_range")
_NOTE = "normalisation"
_STABILITY_MARGIN = 1e-9  # Re(p) must be < -1e-9 |p|: np.roots is accurate far beyond that


@dataclass(frozen=True, eq=False)
class Transfer:
    """A continuous transfer function num(s)/den(s), descending powers of s (float64, read-only)."""

    num: np.ndarray
    den: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "num", frozen_array(np.atleast_1d(self.num)))
        object.__setattr__(self, "den", frozen_array(np.atleast_1d(self.den)))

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


def _matrix22(x, src, path) -> np.ndarray:
    if isinstance(x, np.ndarray):
        x = x.tolist()
    if not isinstance(x, (list, tuple)) or len(x) != 2:
        raise field_error(src, path, "wrong shape: expected [[s_yy, s_yz], [s_zy, s_zz]] (2 x 2)")
    rows = []
    for i, row in enumerate(x):
        v = vector(row, src, f"{path}[{i}]")
        if v.size != 2:
            raise field_error(src, f"{path}[{i}]", f"wrong shape: expected 2 numbers, got {v.size}")
        rows.append(v)
    return np.array(rows)


# --------------------------------------------------------------------------------------------------
# Semantic checks (shared by file parsing and the dataclass constructor)
# --------------------------------------------------------------------------------------------------


def _check_transfer(tr: Transfer, src: str, path: str) -> Transfer:
    num = np.trim_zeros(tr.num, "f")
    den = tr.den
    if den.size == 0:
        raise field_error(src, f"{path}.den", "empty polynomial")
    if den.size > MAX_TRANSFER_ORDER + 1:
        raise field_error(src, f"{path}.den", f"order {den.size - 1}: at most {MAX_TRANSFER_ORDER}")
    if den[0] == 0.0:
        raise field_error(src, f"{path}.den", "leading coefficient den[0] is 0")
    if num.size == 0:
        raise field_error(src, f"{path}.num", "DC gain D(0) is 0 (num is zero): cannot normalise")
    if num.size >= den.size:
        raise field_error(
            src,
            path,
            f"improper: deg num ({num.size - 1}) >= deg den ({den.size - 1}); D_ij must be strictly "
            "proper (the plant has no feed-through)",
        )
    if den[-1] == 0.0:
        raise field_error(src, f"{path}.den", "DC gain D(0) is infinite (den[-1] = 0: a pole at s = 0)")
    if num[-1] == 0.0:
        raise field_error(src, f"{path}.num", "DC gain D(0) is 0 (num[-1] = 0: a zero at s = 0)")
    gain = num[-1] / den[-1]
    if not math.isfinite(gain) or gain == 0.0:
        raise field_error(src, path, f"DC gain D(0) = {float(gain)!r} is not a finite non-zero number")
    poles = np.roots(den)
    if not np.all(np.isfinite(poles)):
        raise field_error(src, f"{path}.den", "cannot compute the poles")
    for p in poles:
        if p.real >= -_STABILITY_MARGIN * abs(p):
            raise field_error(
                src, f"{path}.den", f"unstable: pole at {complex(p):.6g} rad/s has real part >= 0"
            )
    return Transfer(num, den)


def _voltage_range(x, src, path) -> dict:
    d = as_object(x, src, path)
    out = {}
    for k in d:
        if k not in ("Uy", "Uz"):
            raise field_error(src, join_path(path, str(k)), "unexpected key (expected Uy, Uz)")
    for k in ("Uy", "Uz"):
        v = vector(get_key(d, k, src, path), src, f"{path}.{k}")
        if v.size != 2:
            raise field_error(src, f"{path}.{k}", f"wrong shape: expected [min, max] (V), got {v.size} numbers")
        if not v[0] <= v[1]:
            raise field_error(src, f"{path}.{k}", f"min {float(v[0])!r} > max {float(v[1])!r}")
        out[k] = (float(v[0]), float(v[1]))
    return out


def _sample_time(x, src) -> float:
    ts = number(x, src, "sample_time")
    if ts <= 0.0:
        raise field_error(src, "sample_time", f"must be > 0, got {ts!r}")
    return ts


def _is_normalised(tr: Transfer) -> bool:
    return abs(tr.dc_gain - 1.0) <= DC_GAIN_TOLERANCE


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
                 gain included, optional creep) [um per V]; see :mod:`piezo_uio.model.hysteresis_params`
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
        object.__setattr__(self, "sample_time", _sample_time(self.sample_time, src))
        dyn, hyst = {}, {}
        for part, store, cls in (("dynamics", dyn, (Transfer,)), ("hysteresis", hyst, HYSTERESIS_TYPES)):
            given = as_object(getattr(self, part), src, part)
            only_transfer_keys(given, src, part)
            for key in TRANSFERS:
                if key not in given:
                    raise field_error(src, f"{part}.{key}", "missing key")
                if not isinstance(given[key], cls):
                    raise field_error(src, f"{part}.{key}", f"expected a {' or '.join(c.__name__ for c in cls)}")
                store[key] = given[key]
        for key in TRANSFERS:
            dyn[key] = _check_transfer(dyn[key], src, f"dynamics.{key}")
            if not _is_normalised(dyn[key]):
                raise field_error(
                    src,
                    f"dynamics.{key}",
                    f"DC gain {dyn[key].dc_gain!r} is not 1: use Model.from_dict/Model.build to "
                    "normalise (the gain is folded into the PI weights)",
                )
            check_params(hyst[key], src, f"hysteresis.{key}")
        object.__setattr__(self, "dynamics", dyn)
        object.__setattr__(self, "hysteresis", hyst)
        c = _matrix22(self.compliance, src, "compliance")
        c.setflags(write=False)
        object.__setattr__(self, "compliance", c)
        meta = dict(as_object(self.metadata, src, "metadata"))
        for k in meta:
            if k in _RESERVED:
                raise field_error(src, f"metadata.{k}", "reserved key (a model-file field)")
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
        return force_input_matrix(self.compliance)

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
        d = as_object(d, src, "")
        fmt = get_key(d, "format", src, "")
        if fmt != FORMAT:
            raise field_error(src, "format", f"expected {FORMAT!r}, got {fmt!r} (not a piezo_uio model file)")
        ver = get_key(d, "version", src, "")
        if isinstance(ver, bool) or not isinstance(ver, int) or ver not in VERSIONS:
            raise field_error(src, "version", f"unsupported version {ver!r} (this piezo_uio reads "
                       f"{', '.join(map(str, VERSIONS))})")
        ts = _sample_time(get_key(d, "sample_time", src, ""), src)
        units = as_object(get_key(d, "units", src, ""), src, "units")
        for k, v in UNITS.items():
            got = get_key(units, k, src, "units")
            if got != v:
                raise field_error(
                    src, f"units.{k}", f"expected {v!r}, got {got!r} (piezo_uio works in s, V, um, mN)"
                )
        for k in units:
            if k not in UNITS:
                raise field_error(src, f"units.{k}", "unexpected unit key")

        dyn_d = as_object(get_key(d, "dynamics", src, ""), src, "dynamics")
        only_transfer_keys(dyn_d, src, "dynamics")
        dynamics = {}
        for key in TRANSFERS:
            path = f"dynamics.{key}"
            tr = get_key(dyn_d, key, src, "dynamics")
            for part in ("num", "den"):
                x = get_key(tr, part, src, path)
                if isinstance(x, (list, tuple)) and len(x) > MAX_TRANSFER_ORDER + 1:
                    raise field_error(src, f"{path}.{part}", f"{len(x)} coefficients: the order of D_ij is at "
                                      f"most {MAX_TRANSFER_ORDER}")
            num = vector(get_key(tr, "num", src, path), src, f"{path}.num")
            den = vector(get_key(tr, "den", src, path), src, f"{path}.den")
            dynamics[key] = _check_transfer(Transfer(num, den), src, path)

        compliance = _matrix22(get_key(d, "compliance", src, ""), src, "compliance")

        hysteresis = parse_hysteresis_section(get_key(d, "hysteresis", src, ""), src, "hysteresis", version=ver)
        vrange = None
        if "voltage_range" in d:
            if ver < 2:
                raise field_error(src, "voltage_range", "needs a version 2 model file")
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
            check_params(hysteresis[key], src, f"hysteresis.{key}")

        metadata = {k: copy_json(v) for k, v in d.items() if k not in _RESERVED and k != _NOTE}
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
        weights)} (a classical PI) or {key: a parameter object of piezo_uio.model.hysteresis_params, or its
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
                d[k] = copy_json(v)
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
            text = readable_text(self.to_dict(), 1, src, ModelError) + "\n"
        except (TypeError, ValueError) as e:
            raise ModelError(f"{src}: cannot save: {e}") from None
        with AtomicWriter(path, "w", error=ModelError, verb="save", fsync=True) as f:
            f.write(text)
