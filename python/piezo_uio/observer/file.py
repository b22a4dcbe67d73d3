"""The observer file: the :class:`Observer` (the runtime form, its gains, its report and the model it
was designed on) and its JSON format, with the validation of every key on load.

Observer file, version 1 (JSON)::

    {"format": "piezo_uio.observer", "version": 1, "method": "uio" | "inverse" | "kalman",
     "sample_time": Ts, "sizes": {"nx", "nw", "nu", "nout"},
     "model": {... the model file the observer was designed on ...},
     "gains": {... the method's named gains (Eq. 11: H1, H2, G1, G2, G3, K; Kalman: L, Aa, ...) ...},
     "runtime": {"Ao", "Bo", "Co", "Do", "Cp", "Dp"},
     "report": {... the design report ...}}

The ``model`` section is parsed once, on load, by :meth:`piezo_uio.model.model.Model.from_dict` (the one
model parser): an :class:`Observer` holds a :class:`~piezo_uio.model.model.Model`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from piezo_uio.errors import DesignError, ModelError
from piezo_uio.files.jsonfile import json_ready, load_json, save_json
from piezo_uio.model.conventions import RUNTIME_INPUTS
from piezo_uio.model.model import Model
from piezo_uio.observer.structure import spectral_radius

__all__ = ["FORMAT", "VERSION", "METHODS", "Observer", "observer_from_dict", "load_observer"]

FORMAT = "piezo_uio.observer"
VERSION = 1
METHODS = ("uio", "inverse", "kalman")


@dataclass
class Observer:
    """A designed observer in the runtime form (Ao, Bo, Co, Do, Cp, Dp), its gains and report."""

    method: str
    Ts: float
    nx: int
    Ao: np.ndarray  # (nw, nw)
    Bo: np.ndarray  # (nw, 6)
    Co: np.ndarray  # (4 + nx, nw)
    Do: np.ndarray  # (4 + nx, 6)
    Cp: np.ndarray  # (2, nw)
    Dp: np.ndarray  # (2, 4)
    gains: dict = field(default_factory=dict)
    report: dict = field(default_factory=dict)
    model: Model | None = None  #: the model it was designed on (parsed once, at load)

    @property
    def nw(self) -> int:
        return self.Ao.shape[0]

    @property
    def nu(self) -> int:
        return RUNTIME_INPUTS

    @property
    def nout(self) -> int:
        return 4 + self.nx

    @property
    def sizes(self) -> dict:
        return {"nx": self.nx, "nw": self.nw, "nu": RUNTIME_INPUTS, "nout": self.nout}

    @property
    def runtime(self) -> dict:
        return {k: getattr(self, k) for k in ("Ao", "Bo", "Co", "Do", "Cp", "Dp")}

    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "version": VERSION,
            "method": self.method,
            "sample_time": self.Ts,
            "sizes": self.sizes,
            "model": None if self.model is None else self.model.to_dict(),
            "gains": json_ready(self.gains),
            "runtime": json_ready(self.runtime),
            "report": json_ready(self.report),
        }

    def save(self, path) -> None:
        """Write the observer file atomically (temporary file in the same directory, then rename)."""
        save_json(os.fspath(path), self.to_dict(), indent=1, verb="save", fsync=True, readable=True)


def _numeric(value, key, where, dtype=float) -> np.ndarray:
    """``value`` (from a JSON file) as a numeric array; ModelError naming the key when it is not one
    (strings, ragged nesting, integers beyond float range)."""
    try:
        return np.asarray(value, dtype=dtype)
    except (TypeError, ValueError, OverflowError):
        raise ModelError(f"{where}: key {key!r} is not a numeric array (numbers in rows of equal length)") from None


def _matrix(d, key, shape, where):
    if key not in d:
        raise ModelError(f"{where}: missing key {key!r}")
    a = _numeric(d[key], key, where)
    if a.ndim == 1 and len(shape) == 2 and a.size == 0:
        a = a.reshape(shape[0], 0) if shape[1] == 0 else a.reshape(0, shape[1])
    if a.shape != tuple(shape):
        raise ModelError(f"{where}: key {key!r} has shape {a.shape}, expected {tuple(shape)}")
    if not np.all(np.isfinite(a)):
        raise ModelError(f"{where}: key {key!r} contains non-finite numbers")
    return a


def observer_from_dict(d: dict, where: str = "observer", allow_unstable: bool = False) -> Observer:
    """Validate an observer-file dict and build the Observer (errors name the key); the model section is
    parsed by :meth:`piezo_uio.model.model.Model.from_dict`, the one model parser."""
    if not isinstance(d, dict):
        raise ModelError(f"{where}: top level must be a JSON object")
    for key in ("format", "version", "method", "model", "runtime", "report", "gains"):
        if key not in d:
            raise ModelError(f"{where}: missing key {key!r}")
    if d["format"] != FORMAT:
        raise ModelError(f"{where}: key 'format' is {d['format']!r}, expected {FORMAT!r}")
    if d["version"] != VERSION:
        raise ModelError(f"{where}: key 'version' is {d['version']!r}, only {VERSION} is supported")
    if d["method"] not in METHODS:
        raise ModelError(f"{where}: key 'method' is {d['method']!r}, expected one of {METHODS}")
    if not isinstance(d["model"], dict) or "sample_time" not in d["model"]:
        raise ModelError(f"{where}: key 'model.sample_time' missing")
    Ts = d.get("sample_time", d["model"]["sample_time"])
    try:
        Ts = float(Ts)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{where}: key 'sample_time' is not a number") from exc
    if not (math.isfinite(Ts) and Ts > 0):
        raise ModelError(f"{where}: key 'sample_time' must be positive and finite")
    rt = d["runtime"]
    if not isinstance(rt, dict):
        raise ModelError(f"{where}: key 'runtime' must be an object")
    w = f"{where}: runtime"
    if "Ao" not in rt:
        raise ModelError(f"{w}: missing key 'Ao'")
    Ao0 = _numeric(rt["Ao"], "Ao", w) if rt["Ao"] is not None else np.zeros((0,))
    if Ao0.ndim != 2 or Ao0.shape[0] != Ao0.shape[1]:
        raise ModelError(f"{w}: key 'Ao' must be a square matrix, got shape {Ao0.shape}")
    nw = Ao0.shape[0]
    if "Co" not in rt:
        raise ModelError(f"{w}: missing key 'Co'")
    Co0 = _numeric(rt["Co"], "Co", w)
    if Co0.ndim != 2:
        raise ModelError(f"{w}: key 'Co' must be a matrix, got shape {Co0.shape}")
    nout = Co0.shape[0]
    nx = nout - 4
    if nx < 0:
        raise ModelError(f"{w}: key 'Co' must have 4 + nx rows")
    Ao = _matrix(rt, "Ao", (nw, nw), w)
    Bo = _matrix(rt, "Bo", (nw, RUNTIME_INPUTS), w)
    Co = _matrix(rt, "Co", (nout, nw), w)
    Do = _matrix(rt, "Do", (nout, RUNTIME_INPUTS), w)
    Cp = _matrix(rt, "Cp", (2, nw), w)
    Dp = _matrix(rt, "Dp", (2, 4), w)
    rho = spectral_radius(Ao)
    if rho >= 1.0 and not allow_unstable:
        raise DesignError(
            f"{w}: key 'Ao' is not stable (spectral radius {rho:.6g} >= 1); the observer would diverge"
        )
    gains = _gains_from_json(d["gains"], where)
    _check_gains(d["method"], gains, nx, where)
    model = Model.from_dict(d["model"], source=f"{where}: model")
    if abs(model.sample_time - Ts) > 1e-9 * Ts:
        raise ModelError(f"{where}: key 'sample_time' ({Ts:.9g} s) differs from the model's ({model.sample_time:.9g} "
                         "s): the observer was designed at another sample time than its model section says")
    return Observer(method=d["method"], Ts=Ts, nx=nx, Ao=Ao, Bo=Bo, Co=Co, Do=Do, Cp=Cp, Dp=Dp,
                    gains=gains, report=d["report"], model=model)


def _gains_from_json(g, where):
    if not isinstance(g, dict):
        raise ModelError(f"{where}: key 'gains' must be an object")
    out = {}
    for k, v in g.items():
        if isinstance(v, dict):
            out[k] = _gains_from_json(v, f"{where}: gains.{k}")
        elif isinstance(v, list):
            a = _numeric(v, f"gains.{k}", where)
            if not np.all(np.isfinite(a)):
                raise ModelError(f"{where}: key 'gains.{k}' contains non-finite numbers")
            out[k] = a
        else:
            out[k] = v
    return out


def _check_gains(method, gains, nx, where):
    """The named gains that observer_reference needs, with shapes consistent with nx."""
    if method in ("uio", "inverse"):
        shapes = {"H1": (2, 2), "H2": (2, 2), "G1": (2, nx), "G2": (2, nx), "G3": (2, nx),
                  "K": (nx, 2), "Ad": (nx, nx), "Bw": (nx, 4), "BF": (nx, 2), "C": (2, nx)}
        if "filter" not in gains or not isinstance(gains["filter"], dict):
            raise ModelError(f"{where}: missing key 'gains.filter'")
        f = gains["filter"]
        for k in ("Af", "Bf", "Cf", "Df", "Chold"):
            if k not in f:
                raise ModelError(f"{where}: missing key 'gains.filter.{k}'")
        try:
            nf = int(f["order"])
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise ModelError(f"{where}: key 'gains.filter.order' missing or not an integer") from exc
        if not 0 <= nf <= 64:
            raise ModelError(f"{where}: key 'gains.filter.order' must be 0..64, got {nf}")
        fshapes = {"Af": (nf, nf), "Bf": (nf, 1), "Cf": (1, nf), "Df": (1, 1), "Chold": (1, nf)}
        for k, shp in fshapes.items():
            got = _numeric(f[k], f"gains.filter.{k}", where).shape
            if got != shp:
                raise ModelError(f"{where}: key 'gains.filter.{k}' has shape {got}, expected {shp}")
    else:
        na = None
        if "Aa" in gains:
            aa = _numeric(gains["Aa"], "gains.Aa", where)
            na = aa.shape[0] if aa.ndim == 2 else -1
        shapes = {"Aa": (na, na), "L": (na, 2), "Ba": (na, 4), "Ca": (2, na)}
    for k, shp in shapes.items():
        if k not in gains:
            raise ModelError(f"{where}: missing key 'gains.{k}'")
        got = _numeric(gains[k], f"gains.{k}", where).shape
        if got != shp:
            raise ModelError(f"{where}: key 'gains.{k}' has shape {got}, expected {shp}")


def load_observer(path, allow_unstable: bool = False) -> Observer:
    """Read and validate an observer file written by ``Observer.save``."""
    path = os.fspath(path)
    d = load_json(path, ModelError, "observer file")  # (no content gives a traceback: jsonfile)
    return observer_from_dict(d, where=path, allow_unstable=allow_unstable)
