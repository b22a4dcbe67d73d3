"""Reference (numpy) implementation of the front-end operators of model-file version 2.

The exact definitions are in ``docs/hysteresis.md``; this module follows them sample for sample and is
the source of truth the C++ core is compared with (1e-10 over 1e5 samples). Units: u in V, outputs in
um.

Parameters (frozen dataclasses, float64, read-only arrays), one per kind:

* :class:`PIParams`        ``kind = "pi"``: thresholds r_i >= 0 strictly increasing, weights of one sign
* :class:`APIParams`       ``kind = "api"``: a PI plus ``poly`` = [a_2, .., a_P] (P <= 4) of u
* :class:`PreisachParams`  ``kind = "preisach"``: N + 1 strictly increasing edges, N (N + 1) / 2 weights
* :class:`EverettParams`   ``kind = "everett"``: the same fields, a continuous Preisach model (uniform
  density per cell, evaluated through its Everett function; output continuous in u)
* :class:`CreepParams`     optional on any kind: time constants tau_m > 0 [s] (<= 4), relative gains c_m

Operators (state kept between :meth:`run` calls, :meth:`reset` back to rest):

* :class:`PIOperator`, :class:`APIOperator`, :class:`PreisachOperator`, :class:`EverettOperator` and
  :class:`CreepOperator`
  (a hysteresis operator followed by the creep modes); :func:`build_operator` makes the right one from
  a parameter object or a model-file dictionary, ``operator.to_dict()`` gives the dictionary back.
* :class:`FrontEnd`: the four operators of a model, ``run(U (N, 2)) -> g (N, 4)`` in TRANSFERS order.
  :func:`front_end` is the one place where the estimate / plant paths get their Gamma(U) for the kinds
  the compiled core does not run yet (see ``piezo_uio.runtime.plant``).

How each is computed (all vectorised over the samples, exact, not approximations):

* the play operator by a parallel prefix scan: s[k] = clip(s[k-1], u[k] - r, u[k] + r) is the
  composition of clip maps, and clip(clip(x, l1, h1), l2, h2) = clip(x, clip(l1, l2, h2),
  clip(h1, l2, h2)) holds exactly in floating point (min / max only select), so log2(N) doubling
  steps give bit-for-bit the sequential recursion;
* a Preisach relay by a forward fill of its last switching event (u >= alpha sets 1, else u <= beta
  sets 0, otherwise it holds), one relay row at a time;
* the everett memory (turning points, wiping-out) by one pass over the samples that records, per
  sample, the frozen part of the output and the start of the moving branch; the moving term E(x, P)
  is then evaluated for all samples at once (:func:`everett_trace`);
* the creep modes by scipy.signal.lfilter (first-order sections).

A non-finite u[k] holds every operator (plays, relays, the polynomial's last value); the creep modes
keep running on the held h (docs/hysteresis.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from piezo_uio.errors import ModelError


def _lfilter(*args, **kw):
    """scipy.signal.lfilter, imported when first needed (scipy.signal takes ~1 s to import: every
    command that reads a model would pay it)."""
    import scipy.signal

    return scipy.signal.lfilter(*args, **kw)


__all__ = [
    "KINDS",
    "MAX_POLY",
    "MAX_CREEP_MODES",
    "CreepParams",
    "PIParams",
    "APIParams",
    "PreisachParams",
    "EverettParams",
    "EVERETT_EXTRA_MEMORY",
    "everett_trace",
    "everett_cell_columns",
    "parse_hysteresis",
    "hysteresis_to_dict",
    "scaled",
    "play_outputs",
    "relay_outputs",
    "preisach_rows",
    "preisach_centres",
    "preisach_initial",
    "PIOperator",
    "APIOperator",
    "PreisachOperator",
    "EverettOperator",
    "CreepOperator",
    "build_operator",
    "FrontEnd",
    "front_end",
    "is_classical_pi",
]

KINDS = ("pi", "api", "preisach", "everett")
EVERETT_EXTRA_MEMORY = 34  #: everett memory capacity M = N + 34 turning points (docs/hysteresis.md)
MAX_POLY = 3  #: a_2..a_4
MAX_CREEP_MODES = 4
_SCAN_BLOCK = 32  #: samples per block of the play scan (log2 of it doubling steps, then one clip per block)


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def _err(src: str, path: str, msg: str) -> ModelError:
    return ModelError(f"{src}: {path}: {msg}" if path else f"{src}: {msg}")


# ==================================================================================================
# Parameters
# ==================================================================================================


@dataclass(frozen=True, eq=False)
class CreepParams:
    """Creep modes after the hysteresis: z_m = a_m z_m + (1 - a_m) h, g = h + sum c_m z_m,
    a_m = exp(-Ts / tau_m). time_constants tau_m [s] (> 0, at most 4), gains c_m (relative, any sign)."""

    time_constants: np.ndarray
    gains: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "time_constants", _frozen(np.atleast_1d(self.time_constants)))
        object.__setattr__(self, "gains", _frozen(np.atleast_1d(self.gains)))

    def __len__(self) -> int:
        return int(self.time_constants.size)

    def __eq__(self, other):
        if not isinstance(other, CreepParams):
            return NotImplemented
        return np.array_equal(self.time_constants, other.time_constants) and np.array_equal(
            self.gains, other.gains)

    __hash__ = None

    def to_dict(self) -> dict:
        return {"time_constants": self.time_constants.tolist(), "gains": self.gains.tolist()}

    @property
    def static_factor(self) -> float:
        """1 + sum c_m: the static gain of the transfer relative to that of h."""
        return 1.0 + float(np.sum(self.gains))


def _creep_eq(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return a == b


@dataclass(frozen=True, eq=False)
class PIParams:
    """A classical Prandtl-Ishlinskii operator: thresholds r_k [V] and weights w_k (float64); optional
    creep. ``kind`` is "pi"."""

    thresholds: np.ndarray
    weights: np.ndarray
    creep: CreepParams | None = None

    kind = "pi"

    def __post_init__(self):
        object.__setattr__(self, "thresholds", _frozen(np.atleast_1d(self.thresholds)))
        object.__setattr__(self, "weights", _frozen(np.atleast_1d(self.weights)))

    def __len__(self) -> int:
        return int(self.thresholds.size)

    def __eq__(self, other):
        if not isinstance(other, PIParams) or isinstance(other, APIParams) != isinstance(self, APIParams):
            return NotImplemented
        return (np.array_equal(self.thresholds, other.thresholds)
                and np.array_equal(self.weights, other.weights) and _creep_eq(self.creep, other.creep))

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
        object.__setattr__(self, "thresholds", _frozen(np.atleast_1d(self.thresholds)))
        object.__setattr__(self, "weights", _frozen(np.atleast_1d(self.weights)))
        object.__setattr__(self, "poly", _frozen(np.atleast_1d(self.poly)))

    def __len__(self) -> int:
        return int(self.thresholds.size)

    def __eq__(self, other):
        if not isinstance(other, APIParams):
            return NotImplemented
        return (np.array_equal(self.thresholds, other.thresholds)
                and np.array_equal(self.weights, other.weights) and np.array_equal(self.poly, other.poly)
                and _creep_eq(self.creep, other.creep))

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
        object.__setattr__(self, "edges", _frozen(np.atleast_1d(self.edges)))
        object.__setattr__(self, "weights", _frozen(np.atleast_1d(self.weights)))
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
        return (np.array_equal(self.edges, other.edges) and np.array_equal(self.weights, other.weights)
                and self.linear == other.linear and _creep_eq(self.creep, other.creep))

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


def is_classical_pi(p) -> bool:
    """True for a classical PI without creep (what the compiled core of version 1 runs)."""
    return type(p) is PIParams and p.creep is None


# ==================================================================================================
# Validation and (de)serialisation (errors name the source and the key path)
# ==================================================================================================


def _number(x, src, path) -> float:
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.integer, np.floating)):
        raise _err(src, path, f"expected a number, got {x!r}")
    v = float(x)
    if not math.isfinite(v):
        raise _err(src, path, f"non-finite number ({v!r})")
    return v


def _vector(x, src, path) -> np.ndarray:
    if isinstance(x, np.ndarray):
        if x.ndim != 1:
            raise _err(src, path, f"wrong shape: expected a list of numbers, got shape {x.shape}")
        x = x.tolist()
    if not isinstance(x, (list, tuple)):
        raise _err(src, path, f"wrong shape: expected a list of numbers, got {type(x).__name__}")
    out = []
    for i, e in enumerate(x):
        if isinstance(e, (list, tuple, dict, np.ndarray)):
            raise _err(src, f"{path}[{i}]", "wrong shape: expected a number, got a nested value")
        out.append(_number(e, src, f"{path}[{i}]"))
    return np.array(out, dtype=np.float64)


def _get(d, key, src, path):
    if not isinstance(d, Mapping):
        raise _err(src, path, f"expected a JSON object, got {type(d).__name__}")
    if key not in d:
        raise _err(src, f"{path}.{key}", "missing key")
    return d[key]


def _finite(a, src, path):
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise _err(src, f"{path}[{bad[0]}]", f"non-finite number ({float(a[bad[0]])!r})")


def _check_thresholds_weights(r, w, src, path):
    if r.ndim != 1 or w.ndim != 1:
        raise _err(src, path, "wrong shape: thresholds and weights must be 1-D")
    if r.size == 0:
        raise _err(src, f"{path}.thresholds", "empty PI (at least one hysteron is needed)")
    if w.size == 0:
        raise _err(src, f"{path}.weights", "empty PI (at least one hysteron is needed)")
    if r.size != w.size:
        raise _err(src, path, f"thresholds ({r.size}) and weights ({w.size}) differ in length")
    _finite(r, src, f"{path}.thresholds")
    _finite(w, src, f"{path}.weights")
    neg = np.flatnonzero(r < 0.0)
    if neg.size:
        raise _err(src, f"{path}.thresholds[{neg[0]}]", f"negative threshold {float(r[neg[0]])!r}")
    dec = np.flatnonzero(np.diff(r) <= 0.0)
    if dec.size:
        i = int(dec[0]) + 1
        raise _err(src, f"{path}.thresholds[{i}]",
                   f"thresholds must be strictly increasing ({float(r[i - 1])!r} then {float(r[i])!r})")
    if np.any(w > 0.0) and np.any(w < 0.0):
        i = int(np.flatnonzero(np.sign(w) == -np.sign(w[np.flatnonzero(w)[0]]))[0])
        raise _err(src, f"{path}.weights[{i}]",
                   f"weight {float(w[i])!r} has the opposite sign to the first non-zero weight (mixed signs): "
                   "weights must be all >= 0, or all <= 0 for a transfer with a negative static gain")


def check_params(p, src: str = "<hysteresis>", path: str = "hysteresis") -> None:
    """Validate a parameter object (raises ModelError naming ``src: path``)."""
    if isinstance(p, (PIParams, APIParams)):
        _check_thresholds_weights(p.thresholds, p.weights, src, path)
        if isinstance(p, APIParams):
            if p.poly.ndim != 1 or p.poly.size > MAX_POLY:
                raise _err(src, f"{path}.poly", f"at most {MAX_POLY} coefficients (a_2..a_4), got {p.poly.size}")
            _finite(p.poly, src, f"{path}.poly")
    elif isinstance(p, PreisachParams):
        e, w = p.edges, p.weights
        if e.ndim != 1 or e.size < 2:
            raise _err(src, f"{path}.edges", "at least 2 edges (1 cell) are needed")
        _finite(e, src, f"{path}.edges")
        dec = np.flatnonzero(np.diff(e) <= 0.0)
        if dec.size:
            i = int(dec[0]) + 1
            raise _err(src, f"{path}.edges[{i}]",
                       f"edges must be strictly increasing ({float(e[i - 1])!r} then {float(e[i])!r})")
        n = e.size - 1
        if w.ndim != 1 or w.size != n * (n + 1) // 2:
            raise _err(src, f"{path}.weights", f"{n} cells need N (N + 1) / 2 = {n * (n + 1) // 2} weights "
                       f"(rows i = 0..N-1, j = 0..i), got {w.size}")
        _finite(w, src, f"{path}.weights")
        if not math.isfinite(p.linear):
            raise _err(src, f"{path}.linear", f"non-finite number ({p.linear!r})")
    else:
        raise _err(src, path, f"expected hysteresis parameters, got {type(p).__name__}")
    c = p.creep
    if c is not None:
        if not isinstance(c, CreepParams):
            raise _err(src, f"{path}.creep", f"expected CreepParams, got {type(c).__name__}")
        tau, g = c.time_constants, c.gains
        if tau.ndim != 1 or tau.size == 0 or tau.size > MAX_CREEP_MODES:
            raise _err(src, f"{path}.creep.time_constants",
                       f"1 to {MAX_CREEP_MODES} time constants, got {tau.size}")
        if g.ndim != 1 or g.size != tau.size:
            raise _err(src, f"{path}.creep", f"time_constants ({tau.size}) and gains ({g.size}) differ in length")
        _finite(tau, src, f"{path}.creep.time_constants")
        _finite(g, src, f"{path}.creep.gains")
        bad = np.flatnonzero(tau <= 0.0)
        if bad.size:
            raise _err(src, f"{path}.creep.time_constants[{bad[0]}]", f"must be > 0, got {float(tau[bad[0]])!r}")
        if not c.static_factor != 0.0:
            raise _err(src, f"{path}.creep.gains", "1 + sum(gains) is 0: the transfer would have no static gain")


_KEYS = {"pi": ("thresholds", "weights"), "api": ("thresholds", "weights", "poly"),
         "preisach": ("edges", "weights"), "everett": ("edges", "weights")}
_OPTIONAL = {"pi": (), "api": (), "preisach": ("linear",), "everett": ("linear",)}


def parse_hysteresis(d: Mapping[str, Any], src: str = "<dict>", path: str = "hysteresis",
                     version: int = 2):
    """Parameter object from a model-file dictionary (version 1: {"thresholds", "weights"} = pi)."""
    if not isinstance(d, Mapping):
        raise _err(src, path, f"expected a JSON object, got {type(d).__name__}")
    if version == 1:
        kind = "pi"
        allowed = ("thresholds", "weights")
    elif "kind" not in d:  # version 2 without a kind: the version 1 object (a classical PI), creep allowed
        kind = "pi"
        allowed = ("thresholds", "weights", "creep")
    else:
        kind = d["kind"]
        if kind not in KINDS:
            raise _err(src, f"{path}.kind", f"unknown kind {kind!r} (expected one of {', '.join(KINDS)})")
        allowed = ("kind", "creep") + _KEYS[kind] + _OPTIONAL[kind]
    for k in d:
        if k not in allowed:
            raise _err(src, f"{path}.{k}", f"unexpected key for kind {kind!r} (expected {', '.join(allowed)})")
    creep = None
    if "creep" in d:
        c = d["creep"]
        tau = _vector(_get(c, "time_constants", src, f"{path}.creep"), src, f"{path}.creep.time_constants")
        gains = _vector(_get(c, "gains", src, f"{path}.creep"), src, f"{path}.creep.gains")
        for k in c:
            if k not in ("time_constants", "gains"):
                raise _err(src, f"{path}.creep.{k}", "unexpected key (expected time_constants, gains)")
        creep = CreepParams(tau, gains)
    vals = {k: _vector(_get(d, k, src, path), src, f"{path}.{k}") for k in _KEYS[kind]}
    for k in _OPTIONAL[kind]:
        if k in d:
            vals[k] = _number(d[k], src, f"{path}.{k}")
    cls = {"pi": PIParams, "api": APIParams, "preisach": PreisachParams, "everett": EverettParams}[kind]
    p = cls(**vals, creep=creep)
    check_params(p, src, path)
    return p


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
    weights scaled; creep gains are relative and stay)."""
    if isinstance(p, APIParams):
        return APIParams(p.thresholds, p.weights * gain, p.poly * gain, p.creep)
    if isinstance(p, PIParams):
        return PIParams(p.thresholds, p.weights * gain, p.creep)
    if isinstance(p, PreisachParams):
        return type(p)(p.edges, p.weights * gain, p.creep, p.linear * gain)
    raise ModelError(f"scaled: expected hysteresis parameters, got {type(p).__name__}")


# ==================================================================================================
# Vectorised primitives
# ==================================================================================================


def _as_input(u, what="u") -> np.ndarray:
    u = np.asarray(u, dtype=np.float64)
    if u.ndim != 1:
        raise ModelError(f"{what}: expected a 1-D array of voltages, got shape {u.shape}")
    return u


def play_outputs(u, thresholds, initial=None) -> np.ndarray:
    """Play outputs s (N, n) of Eq. 6 for u (N,) and thresholds (n,), from s[-1] = ``initial`` (n,)
    (default 0). A non-finite u[k] holds every play. Bit-for-bit the sequential recursion (parallel
    prefix scan of clip maps, see the module doc)."""
    u = _as_input(u)
    r = np.asarray(thresholds, dtype=np.float64).reshape(-1)
    s0 = np.zeros(r.size) if initial is None else np.asarray(initial, dtype=np.float64).reshape(-1)
    if s0.shape != r.shape:
        raise ModelError(f"play_outputs: initial has {s0.size} states for {r.size} thresholds")
    n, m = u.size, r.size
    if n == 0:
        return np.zeros((0, m))
    B = _SCAN_BLOCK
    nb = -(-n // B)
    uu = np.full(nb * B, np.nan)
    uu[:n] = u
    fin = np.isfinite(uu)[:, None]
    lo = np.where(fin, uu[:, None] - r[None, :], -np.inf).reshape(nb, B, m)
    hi = np.where(fin, uu[:, None] + r[None, :], np.inf).reshape(nb, B, m)
    # Hillis-Steele inclusive scan inside each block of B samples: map[k] <- map[k] o map[k - d]
    d = 1
    while d < B:
        lc, hc = lo[:, d:], hi[:, d:]
        new_lo = np.minimum(np.maximum(lo[:, :-d], lc), hc)
        new_hi = np.minimum(np.maximum(hi[:, :-d], lc), hc)
        lo[:, d:] = new_lo
        hi[:, d:] = new_hi
        d *= 2
    # the state entering each block, block by block (exact: one clip per block)
    start = np.empty((nb, m))
    s = s0.copy()
    lo_end, hi_end = lo[:, -1], hi[:, -1]
    for b in range(nb):
        start[b] = s
        s = np.minimum(np.maximum(s, lo_end[b]), hi_end[b])
    out = np.minimum(np.maximum(start[:, None, :], lo), hi).reshape(nb * B, m)
    return out[:n]


def preisach_centres(edges) -> np.ndarray:
    e = np.asarray(edges, dtype=np.float64)
    return 0.5 * (e[:-1] + e[1:])


def preisach_initial(edges) -> np.ndarray:
    """Demagnetised relay states R_ij[-1] (flat, rows i, j <= i): 1 where c_i + c_j < 0."""
    c = preisach_centres(edges)
    i, j = np.tril_indices(c.size)
    return (c[i] + c[j] < 0.0).astype(np.float64)


def preisach_rows(u, edges, initial_counts=None) -> np.ndarray:
    """Relay-row counts k (N, N_cells) (int): in row i the relays j < k_i are up (docs/hysteresis.md,
    the O(N) form), for u (N,), from ``initial_counts`` (default: demagnetised, k_i = #{j <= i :
    c_j < -c_i}). Vectorised per row: between two samples with u >= c_i (which set k_i = i + 1) k_i is
    the running minimum of #{j <= i : c_j < u} (a segmented cumulative minimum)."""
    u = _as_input(u)
    c = preisach_centres(edges)
    N = c.size
    k0 = (_initial_counts(c) if initial_counts is None
          else np.asarray(initial_counts, dtype=np.int64).reshape(-1))
    fin = np.isfinite(u)
    cnt = np.searchsorted(c, np.where(fin, u, 0.0), side="left")  # #{j : c_j < u}
    out = np.empty((u.size, N), dtype=np.int64)
    big = N + 2
    for i in range(N):
        full = fin & (u >= c[i])
        m = np.where(fin, np.minimum(cnt, i + 1), i + 1)
        m[full] = i + 1
        seg = np.cumsum(full)  # segment 0 starts from the initial count, segment s at the s-th reset
        v = np.r_[k0[i], m] - np.r_[0, seg] * big
        out[:, i] = (np.minimum.accumulate(v) + np.r_[0, seg] * big)[1:]
    return out


def _initial_counts(c) -> np.ndarray:
    i, j = np.tril_indices(c.size)
    up = (c[i] + c[j] < 0.0)
    return np.bincount(i, weights=up, minlength=c.size).astype(np.int64)


def relay_outputs(u, edges, initial=None) -> np.ndarray:
    """Relay states R (N, N (N + 1) / 2) (float 0/1) of the Preisach triangle for u (N,), in the flat
    order of ``weights`` (i = 0..N-1, j = 0..i), from the relay states ``initial`` (default:
    demagnetised): the regressors of a Preisach fit."""
    c = preisach_centres(edges)
    ii, jj = np.tril_indices(c.size)
    k0 = None
    if initial is not None:
        R = np.asarray(initial, dtype=np.float64).reshape(-1)
        k0 = np.bincount(ii, weights=R, minlength=c.size).astype(np.int64)
    k = preisach_rows(u, edges, k0)
    return (jj[None, :] < k[:, ii]).astype(np.float64)


# ==================================================================================================
# Operators
# ==================================================================================================


class _Base:
    params: Any

    def _linear(self, u):
        """a_1 u with the last finite u held over non-finite samples (self.last_u carries over)."""
        a1 = getattr(self.params, "linear", 0.0)
        if a1 == 0.0 or u.size == 0:
            return 0.0
        fin = np.isfinite(u)
        idx = np.maximum.accumulate(np.where(fin, np.arange(u.size), -1))
        uf = np.where(idx >= 0, u[np.maximum(idx, 0)], self.last_u)
        self.last_u = float(uf[-1])
        return a1 * uf

    def to_dict(self) -> dict:
        return hysteresis_to_dict(self.params)

    def __call__(self, u) -> np.ndarray:
        return self.run(u)


class PIOperator(_Base):
    """g[k] = sum_i w_i s_i[k] (Eq. 6-7), plays from 0."""

    def __init__(self, params: PIParams):
        check_params(params, "<operator>", "pi")
        self.params = params
        self.reset()

    def reset(self) -> None:
        self.state = np.zeros(len(self.params.thresholds))

    def _h(self, u):
        s = play_outputs(u, self.params.thresholds, self.state)
        if s.shape[0]:
            self.state = s[-1].copy()
        return s @ self.params.weights

    def run(self, u) -> np.ndarray:
        """g (N,) for u (N,); state carries over."""
        return self._h(_as_input(u))


class APIOperator(PIOperator):
    """g[k] = sum_i w_i s_i[k] + sum_p a_p u[k]^p (a non-finite u holds the polynomial's last value)."""

    def __init__(self, params: APIParams):
        check_params(params, "<operator>", "api")
        self.params = params
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.last_u = 0.0

    def _h(self, u):
        g = super()._h(u)
        fin = np.isfinite(u)
        # the last finite u (the initial 0 before the first): poly(0) = 0 is the rest value
        idx = np.maximum.accumulate(np.where(fin, np.arange(u.size), -1))
        uf = np.where(idx >= 0, u[np.maximum(idx, 0)], self.last_u)
        if uf.size:
            self.last_u = float(uf[-1])
        for p, a in enumerate(self.params.poly, start=2):
            g = g + a * uf ** p
        return g


class PreisachOperator(_Base):
    """g[k] = sum_{j <= i} mu_ij (R_ij[k] - R_ij[-1]), relays on the triangle (docs/hysteresis.md),
    computed in the row form g = sum_i P_i(k_i) - P_i(k_i[-1]) (P_i the prefix sums of row i)."""

    def __init__(self, params: PreisachParams):
        check_params(params, "<operator>", "preisach")
        self.params = params
        c = preisach_centres(params.edges)
        self.k0 = _initial_counts(c)
        N = c.size
        # prefix sums P_i(m), m = 0..i+1, padded to N + 1 columns
        self.P = np.zeros((N, N + 1))
        w = params.weights
        for i in range(N):
            row = w[i * (i + 1) // 2: i * (i + 1) // 2 + i + 1]
            self.P[i, 1:i + 2] = np.cumsum(row)
            self.P[i, i + 2:] = self.P[i, i + 1]
        self.g0 = float(np.sum(self.P[np.arange(N), self.k0]))
        self.reset()

    def reset(self) -> None:
        self.state = self.k0.copy()
        self.last_u = 0.0

    def _h(self, u):
        if u.size == 0:
            return np.zeros(0)
        k = preisach_rows(u, self.params.edges, self.state)
        self.state = k[-1].copy()
        g = self.P[np.arange(k.shape[1])[None, :], k].sum(axis=1) - self.g0
        return g + self._linear(u)

    def run(self, u) -> np.ndarray:
        return self._h(_as_input(u))


class _EverettTables:
    """What E(a, b) needs (docs/hysteresis.md, "everett"): the edges, the off-diagonal prefix table
    C[p, q] = sum_{q <= j < i < p} mu_ij ((N+1) x (N+1); E's off-diagonal part is its bilinear
    interpolation at the fractional cell indices of a and b) and the diagonal masses with their prefix
    sums."""

    def __init__(self, edges, weights):
        e = np.asarray(edges, dtype=np.float64)
        w = np.asarray(weights, dtype=np.float64)
        N = e.size - 1
        M = np.zeros((N, N))
        ii, jj = np.tril_indices(N)
        M[ii, jj] = w
        self.diag = np.diag(M).copy()
        off = np.tril(M, -1)
        S = np.zeros((N, N + 1))
        S[:, :N] = np.cumsum(off[:, ::-1], axis=1)[:, ::-1]  # S[i, q] = sum_{j >= q} M[i, j], j < i
        C = np.zeros((N + 1, N + 1))
        C[1:, :] = np.cumsum(S, axis=0)
        self.C = C
        self.dcum = np.r_[0.0, np.cumsum(self.diag)]
        self.e = e
        self.h = np.diff(e)
        self.N = N
        self.elist = e.tolist()
        self.capacity = N + EVERETT_EXTRA_MEMORY
        self.tril = np.tril_indices(N)
        self.diag_flat = np.flatnonzero(self.tril[0] == self.tril[1])

    def locate(self, x):
        """(cell index, position in the cell in [0, 1]) of clipped values x (array)."""
        i = np.clip(np.searchsorted(self.e, x, side="right") - 1, 0, self.N - 1)
        return i, np.clip((x - self.e[i]) / self.h[i], 0.0, 1.0)

    def E(self, a, b) -> np.ndarray:
        """E(a, b) for arrays a >= b (clipped to the edges)."""
        a = np.clip(np.asarray(a, dtype=np.float64), self.e[0], self.e[-1])
        b = np.clip(np.asarray(b, dtype=np.float64), self.e[0], self.e[-1])
        ia, s = self.locate(a)
        ib, t = self.locate(b)
        C = self.C
        off = ((1 - s) * (1 - t) * C[ia, ib] + s * (1 - t) * C[ia + 1, ib] + (1 - s) * t * C[ia, ib + 1]
               + s * t * C[ia + 1, ib + 1])
        same = ia == ib
        d_same = self.diag[ia] * np.maximum(s - t, 0.0) ** 2
        d_apart = (self.dcum[ia] - self.dcum[np.minimum(ib + 1, ia)] + self.diag[ia] * s * s
                   + self.diag[ib] * (1 - t) ** 2)
        return off + np.where(same, d_same, d_apart)

    def E1(self, a: float, b: float) -> float:
        return float(self.E(np.array([a]), np.array([b]))[0])


class _EverettMemory:
    """The turning-point memory of docs/hysteresis.md ("everett"), one sample at a time: m (turning
    points m_0..m_n, m_n the moving end) and C (partial sums C_0..C_{n-1}; [0] at n = 0)."""

    def __init__(self, tables: _EverettTables):
        self.t = tables
        e = tables.elist
        N = tables.N
        self.m = [e[0]]
        self.C = [0.0]
        seq = []
        k = 0
        while True:
            if not e[N - k] > 0.0:
                break
            seq.append(e[N - k])
            if not e[k + 1] < 0.0:
                break
            seq.append(e[k + 1])
            k += 1
        seq.append(0.0)
        for x in seq:
            self.step(x)

    def term(self, q: int) -> float:
        m = self.m
        if q % 2:
            return self.t.E1(m[q], m[q - 1])
        return -self.t.E1(m[q - 1], m[q])

    def step(self, x: float) -> None:
        e = self.t.elist
        _update(self.m, self.C, min(max(x, e[0]), e[-1]), self.t.capacity, self.t.E1)

    def output(self) -> float:
        n = len(self.m) - 1
        return 0.0 if n == 0 else self.C[n - 1] + self.term(n)

    def snapshot(self):
        return list(self.m), list(self.C)

    def restore(self, snap) -> None:
        self.m, self.C = list(snap[0]), list(snap[1])


def _events_of(m, C):
    """The event bookkeeping of a memory: (Cid, parent, a, b, sign) lists, Cid[k] the event of C[k];
    the existing partial sums become the first events (their (a, b, sign) from the turning points)."""
    Cid, parent, ea, eb, es = [], [], [], [], []
    for k in range(len(C)):
        if k == 0:
            parent.append(-1); ea.append(0.0); eb.append(0.0); es.append(0.0)
        else:
            a, b, sg = (m[k], m[k - 1], 1.0) if k % 2 else (m[k - 1], m[k], -1.0)
            parent.append(Cid[k - 1]); ea.append(a); eb.append(b); es.append(sg)
        Cid.append(len(ea) - 1)
    return Cid, parent, ea, eb, es


def _reversal(m, C, x, cap, E1, book=None) -> None:
    """Rule 2 of docs/hysteresis.md ("everett"): freeze the moving end m_n and append x (first the
    innermost loop forgotten when the memory is full); ``book`` (from _events_of) records the event."""
    n = len(m) - 1
    if n == 0:
        m.append(x)
        return
    if n + 2 > cap:
        del m[n - 1:n + 1]
        del C[n - 1]
        if book is not None:
            del book[0][n - 1]
        m.append(x)
        return
    a, b, sg = (m[n], m[n - 1], 1.0) if n % 2 else (m[n - 1], m[n], -1.0)
    C.append(C[n - 1] + sg * E1(a, b))
    if book is not None:
        Cid, parent, ea, eb, es = book
        parent.append(Cid[n - 1]); ea.append(a); eb.append(b); es.append(sg)
        Cid.append(len(ea) - 1)
    m.append(x)


def _update(m, C, x, cap, E1, book=None) -> None:
    """Rules 1-4 of docs/hysteresis.md ("everett") for one clipped, finite input x: the memory (m, C)
    updated in place; ``book`` (from _events_of) follows the partial sums."""
    n = len(m) - 1
    if x == m[n]:
        return
    rising = n % 2 == 1
    if n == 0 or (rising and x < m[n]) or (not rising and x > m[n]):
        _reversal(m, C, x, cap, E1, book)
    else:
        m[n] = x
    n = len(m) - 1
    rising = n % 2 == 1
    while n >= 3 and ((rising and x >= m[n - 2]) or (not rising and x <= m[n - 2])):
        del m[n - 2:n]
        del C[n - 2:n]
        if book is not None:
            del book[0][n - 2:n]
        n -= 2


def _everett_trace_loop(u, tables: _EverettTables, memory: "_EverettMemory", events: bool = False):
    """(The per-sample form of :func:`everett_trace`, kept as its test.) One pass of the everett memory over u (clipped; non-finite samples hold), from ``memory``
    (updated in place). Returns (frozen (N,), a (N,), b (N,), sign (N,)): the output is
    F[k] = frozen[k] + sign[k] E(a[k], b[k]) (a rise from the minimum P = m_{n-1}: a = x, b = P,
    sign +1; a fall from the maximum P: a = P, b = x, sign -1; n = 0: sign 0).

    With ``events=True`` it also returns (event_level, event_parent, event_a, event_b, event_sign,
    level_at_sample): every frozen partial sum C as an event (parent event + sign E(a, b)) and, per
    sample, the event whose C is the sample's frozen part, for the regressor columns of a fit
    (:func:`everett_cell_columns`)."""
    lo, hi = tables.elist[0], tables.elist[-1]
    cap = tables.capacity
    m, C = memory.m, memory.C
    n_s = len(u)
    frozen = np.empty(n_s)
    A = np.empty(n_s)
    B = np.empty(n_s)
    sgn = np.empty(n_s)
    book = _events_of(m, C) if events else None
    Cid, ev_parent, ev_a, ev_b, ev_s = book if events else ([], [], [], [], [])
    level = np.empty(n_s, dtype=np.int64) if events else None
    E1 = tables.E1
    uu = np.asarray(u, dtype=np.float64).tolist()
    for k, x in enumerate(uu):
        if x == x and x not in (math.inf, -math.inf):
            _update(m, C, lo if x < lo else (hi if x > hi else x), cap, E1, book)
        n = len(m) - 1
        if n == 0:
            frozen[k], A[k], B[k], sgn[k] = 0.0, lo, lo, 0.0
            if events:
                level[k] = Cid[0]
        else:
            frozen[k] = C[n - 1]
            if n % 2:
                A[k], B[k], sgn[k] = m[n], m[n - 1], 1.0
            else:
                A[k], B[k], sgn[k] = m[n - 1], m[n], -1.0
            if events:
                level[k] = Cid[n - 1]
    if not events:
        return frozen, A, B, sgn
    ev = (np.array(ev_parent, dtype=np.int64), np.array(ev_a), np.array(ev_b), np.array(ev_s))
    return frozen, A, B, sgn, ev, level


def everett_trace(u, tables: _EverettTables, memory: "_EverettMemory", events: bool = False):
    """One pass of the everett memory over u (clipped; non-finite samples hold), from ``memory``
    (updated in place). Returns (frozen (N,), a (N,), b (N,), sign (N,)): the output is
    F[k] = frozen[k] + sign[k] E(a[k], b[k]) (a rise from the minimum P = m_{n-1}: a = x, b = P,
    sign +1; a fall from the maximum P: a = P, b = x, sign -1; n = 0: sign 0).

    With ``events=True`` it also returns ((parent, a, b, sign) of every frozen partial sum C as an
    event: its parent event + sign E(a, b); level (N,): per sample, the event whose C is the sample's
    frozen part), for the regressor columns of a fit (:func:`everett_cell_columns`).

    Exactly the per-sample rules of docs/hysteresis.md, taken a monotone run of the input at a time:
    within a run only the moving end changes, and the wiping-out points are where the (monotone) run
    passes the older turning points, found by a binary search; so the Python work is per run and per
    wiped pair, not per sample."""
    lo, hi = tables.elist[0], tables.elist[-1]
    cap = tables.capacity
    m, C = memory.m, memory.C
    u = np.asarray(u, dtype=np.float64)
    n_s = u.size
    frozen = np.empty(n_s)
    A = np.empty(n_s)
    B = np.empty(n_s)
    sgn = np.empty(n_s)
    level = np.empty(n_s, dtype=np.int64) if events else None
    book = _events_of(m, C) if events else None
    Cid, ev_parent, ev_a, ev_b, ev_s = book if events else ([], [], [], [], [])
    if n_s == 0:
        out = (frozen, A, B, sgn)
        if not events:
            return out
        return out + ((np.array(ev_parent, dtype=np.int64), np.array(ev_a), np.array(ev_b), np.array(ev_s)), level)
    E1 = tables.E1
    # the clipped input, non-finite samples holding the last value (the memory's end before the first)
    fin = np.isfinite(u)
    x = np.clip(np.where(fin, u, 0.0), lo, hi)
    idx = np.maximum.accumulate(np.where(fin, np.arange(n_s), -1))
    x = np.where(idx >= 0, x[np.maximum(idx, 0)], m[-1])
    # monotone runs of z = [memory end, x...]: a run starts where the direction of change turns
    z = np.r_[m[-1], x]
    d = np.sign(np.diff(z))
    nz = np.flatnonzero(d != 0)
    # direction per sample, forward-filled over repeated values (0 before the first change)
    di = np.maximum.accumulate(np.where(d != 0, np.arange(n_s), -1))
    dirs = np.where(di >= 0, d[np.maximum(di, 0)], 0.0)
    starts = nz[np.r_[True, d[nz][1:] != d[nz][:-1]]] if nz.size else np.zeros(0, dtype=np.int64)
    bounds = np.r_[0, starts, n_s] if (starts.size == 0 or starts[0] != 0) else np.r_[starts, n_s]

    def fill(k0, k1):
        n = len(m) - 1
        if n == 0:
            frozen[k0:k1], A[k0:k1], B[k0:k1], sgn[k0:k1] = 0.0, lo, lo, 0.0
            if events:
                level[k0:k1] = Cid[0]
            return
        frozen[k0:k1] = C[n - 1]
        if n % 2:
            A[k0:k1], B[k0:k1], sgn[k0:k1] = x[k0:k1], m[n - 1], 1.0
        else:
            A[k0:k1], B[k0:k1], sgn[k0:k1] = m[n - 1], x[k0:k1], -1.0
        if events:
            level[k0:k1] = Cid[n - 1]

    for r in range(bounds.size - 1):
        k0, k1 = int(bounds[r]), int(bounds[r + 1])
        dr = dirs[k0]
        if dr != 0:
            xs = float(x[k0])
            n = len(m) - 1
            rising = n % 2 == 1
            if n == 0 or (rising and dr < 0) or (not rising and dr > 0):  # a reversal at k0
                _reversal(m, C, xs, cap, E1, book)
            # the run's samples, wiping out where x passes m[n-2]
            seg = x[k0:k1]
            pos = 0
            while True:
                n = len(m) - 1
                if n < 3:
                    break
                rising = n % 2 == 1
                t = m[n - 2]
                # first sample of the run at or beyond t (the run is monotone in its direction)
                j = int(np.searchsorted(seg, t, side="left")) if rising else int(np.searchsorted(-seg, -t, side="left"))
                j = max(j, pos)
                if j >= seg.size:
                    break
                fill(k0 + pos, k0 + j)
                pos = j
                del m[n - 2:n]
                del C[n - 2:n]
                if events:
                    del Cid[n - 2:n]
            fill(k0 + pos, k1)
            m[-1] = float(x[k1 - 1]) if len(m) > 1 else m[-1]
        else:
            fill(k0, k1)
    out = (frozen, A, B, sgn)
    if not events:
        return out
    ev = (np.array(ev_parent, dtype=np.int64), np.array(ev_a), np.array(ev_b), np.array(ev_s))
    return out + (ev, level)


def _cell_fractions(tables: _EverettTables, a, b, sign=None, transposed: bool = False) -> np.ndarray:
    """(len(a), N (N + 1) / 2): each cell's share of E(a, b) per unit mass (the regressors of E):
    s_i(a) r_j(b) off the diagonal, max(s_i(a) - (1 - r_i(b)), 0)^2 on it; times ``sign`` per row.
    ``transposed``: the (cells, len(a)) array instead (contiguous along the samples, for filtering)."""
    e, h = tables.e, tables.h
    a = np.clip(np.asarray(a, dtype=np.float64), e[0], e[-1])
    b = np.clip(np.asarray(b, dtype=np.float64), e[0], e[-1])
    S = np.clip((a[None, :] - e[:-1, None]) / h[:, None], 0.0, 1.0)  # (N, n)
    R = np.clip((e[1:, None] - b[None, :]) / h[:, None], 0.0, 1.0)
    D = np.maximum(S + R - 1.0, 0.0) ** 2
    if sign is not None:
        S *= sign[None, :]
        D *= sign[None, :]
    ii, jj = tables.tril
    out = S[ii]
    out *= R[jj]
    out[tables.diag_flat] = D
    return out if transposed else out.T


def everett_cell_columns(u, edges, filt=None, rows=None, chunk: int = 16384) -> np.ndarray:
    """The regressor columns of an everett fit: phi (len(rows), N (N + 1) / 2) with
    F - F_0 = phi @ mu for u from the demagnetised state (docs/hysteresis.md), so that the operator's
    output is ``phi @ weights + linear * u``. ``filt = (b, a)``: every column passed through that
    linear filter (scipy.signal.lfilter, from rest) before ``rows`` (default: every sample) are taken;
    computed in chunks of samples, so memory stays at chunk x cells."""
    u = _as_input(u)
    e = np.asarray(edges, dtype=np.float64)
    N = e.size - 1
    ncell = N * (N + 1) // 2
    tab = _EverettTables(e, np.zeros(ncell))
    mem = _EverettMemory(tab)
    n0 = len(mem.m) - 1
    m_init = list(mem.m)
    n_c0 = len(mem.C)
    _, A, B, sg, ev, level = everett_trace(u, tab, mem, events=True)
    parent, ea, eb, es = ev
    # the cell fractions of every frozen partial sum (an event = its parent + sign E(a, b))
    V = np.zeros((parent.size, ncell))
    if parent.size > 1:
        Fr = _cell_fractions(tab, ea[1:], eb[1:]) * es[1:, None]
        for q in range(1, parent.size):
            V[q] = V[parent[q]] + Fr[q - 1]
    # F_0 per cell: the initial memory's frozen part (its last partial sum, event n_c0 - 1) + its moving term
    init = np.zeros(ncell)
    if n0 >= 1:
        a0, b0, s0 = ((m_init[n0], m_init[n0 - 1], 1.0) if n0 % 2 else (m_init[n0 - 1], m_init[n0], -1.0))
        init = V[n_c0 - 1] + s0 * _cell_fractions(tab, np.array([a0]), np.array([b0]))[0]
    rows = np.arange(u.size) if rows is None else np.asarray(rows, dtype=np.int64)
    fb = fa = None
    if filt is not None:
        fb, fa = (np.atleast_1d(np.asarray(x, dtype=np.float64)) for x in filt)
    # the frozen part V[level] - F_0 is piecewise constant: through the filter it is a sum of step
    # responses, one per change of level, read at the rows only (a product of a rows x changes matrix
    # with the changes' vectors); with very many changes (a noisy voltage) it goes with the moving part
    rows = np.arange(u.size) if rows is None else np.asarray(rows, dtype=np.int64)
    change = np.flatnonzero(np.diff(level)) + 1 if u.size else np.zeros(0, dtype=np.int64)
    change = np.r_[0, change] if u.size else change
    frozen_apart = rows.size * change.size <= 20_000_000  # the rows x changes matrix: <= 160 MB
    out = np.zeros((rows.size, ncell))
    if frozen_apart and u.size:
        delta = np.diff(np.vstack([init[None, :], V[level[change]]]), axis=0)  # (changes, cells)
        step = _lfilter(fb, fa, np.ones(u.size)) if filt is not None else np.ones(u.size)
        lag = rows[:, None] - change[None, :]
        H = np.where(lag >= 0, step[np.maximum(lag, 0)], 0.0)
        out += H @ delta
    zi = None
    if filt is not None:
        zi = np.zeros((ncell, max(fa.size, fb.size) - 1))
    for c0 in range(0, u.size, chunk):
        c1 = min(u.size, c0 + chunk)
        part = _cell_fractions(tab, A[c0:c1], B[c0:c1], sg[c0:c1], transposed=True)  # (cells, samples)
        if not frozen_apart:
            part += (V[level[c0:c1]] - init[None, :]).T
        if filt is not None:
            part, zi = _lfilter(fb, fa, part, axis=1, zi=zi)
        sel = (rows >= c0) & (rows < c1)
        out[sel] += part[:, rows[sel] - c0].T
    return out


class EverettOperator(_Base):
    """g[k] = a_1 u[k] + F[k] - F_0: the continuous Preisach model of docs/hysteresis.md ("everett"),
    turning-point memory of capacity N + 34, from the demagnetised state."""

    def __init__(self, params: EverettParams):
        check_params(params, "<operator>", "everett")
        self.params = params
        self.tables = _EverettTables(params.edges, params.weights)
        self.reset()

    def reset(self) -> None:
        self.memory = _EverettMemory(self.tables)
        self.F0 = self.memory.output()
        self.last_u = 0.0

    def run(self, u) -> np.ndarray:
        u = _as_input(u)
        if u.size == 0:
            return np.zeros(0)
        frozen, A, B, sg = everett_trace(u, self.tables, self.memory)
        F = frozen + sg * self.tables.E(A, B)
        g = F - self.F0
        return g + self._linear(u)


class CreepOperator(_Base):
    """h = hysteresis(u); z_m[k] = a_m z_m[k-1] + (1 - a_m) h[k]; g = h + sum c_m z_m."""

    def __init__(self, inner: _Base, creep: CreepParams, sample_time: float):
        ts = float(sample_time)
        if not (ts > 0 and math.isfinite(ts)):
            raise ModelError(f"creep: sample_time must be > 0, got {sample_time!r}")
        self.inner = inner
        self.creep = creep
        self.sample_time = ts
        self.a = np.exp(-ts / creep.time_constants)
        self.reset()

    @property
    def params(self):
        return self.inner.params

    def reset(self) -> None:
        self.inner.reset()
        self.z = np.zeros(self.a.size)

    def run(self, u) -> np.ndarray:
        h = self.inner.run(u)
        g = h.copy()
        for m, (a, c) in enumerate(zip(self.a, self.creep.gains)):
            zm, zf = _lfilter([1.0 - a], [1.0, -a], h, zi=[a * self.z[m]])
            if zm.size:
                self.z[m] = zm[-1]
            g += c * zm
        return g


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

    KEYS = ("yy", "yz", "zy", "zz")

    def __init__(self, hysteresis: Mapping[str, Any], sample_time: float):
        self.ops = [build_operator(hysteresis[k], sample_time, f"hysteresis.{k}") for k in self.KEYS]

    def reset(self) -> None:
        for op in self.ops:
            op.reset()

    def run(self, U) -> np.ndarray:
        U = np.asarray(U, dtype=np.float64)
        if U.ndim != 2 or U.shape[1] != 2:
            raise ModelError(f"U: expected shape (N, 2), got {U.shape}")
        g = np.empty((U.shape[0], 4))
        for t, (k, op) in enumerate(zip(self.KEYS, self.ops)):
            g[:, t] = op.run(U[:, 0 if k[1] == "y" else 1])
        return g


def front_end(model) -> FrontEnd:
    """The Python front end g = Gamma(U) of a model (every kind, with creep)."""
    return FrontEnd(model.hysteresis, model.sample_time)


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
