"""Observer design: the paper's inverse-dynamics UIO, the open-loop inverse and a Kalman filter.

Everything is designed in discrete time on the exact ZOH plant of ``realization.discretize``::

    x[k+1] = Ad x[k] + Bw g[k] + BF F[k],      delta[k] = C x[k] (+ sensor noise)

and produces the one runtime form of docs/ARCHITECTURE.md ("Observer runtime")::

    u[k] = [y[k], z[k], g(4)],   out[k] = Co w[k] + Do u[k] = [Fy_hat, Fz_hat, y_hat, z_hat, x_hat (n)]
    w[k+1] = Ao w[k] + Bo u[k],   delta_pred[k] = Cp w[k] + Dp g[k]   (replaces a non-finite delta[k])

Methods (docs/observer_design_notes.md has the derivations and the figures reached):

``"uio"`` -- native discrete-time inverse-dynamics UIO (Liu & Peng; paper Eq. 9-12).
    With M = (C BF)^-1 (2x2; relative degree one), the force that moved the state from k-1 to k is
    ``F[k-1] = M (delta[k] - C Ad x[k-1] - C Bw g[k-1])``. The observer::

        Fraw[k-1] = H1 delta[k-1] + H2 delta'[k] + G1 xhat[k-1] + G2 xhat'[k] + G3 beta[k-1]   (Eq. 11)
        xhat[k]   = Ad xhat[k-1] + beta[k-1] + BF Fraw[k-1] + K (delta[k-1] - C xhat[k-1])  (Eq. 9)
        Fhat[k]   = filter(Fraw)[k]                                                          (Eq. 12)

    with ``delta'[k] = (delta[k] - delta[k-1]) / Ts`` (backward difference), ``beta[k-1] = Bw g[k-1]``
    and the gains ``H1 = M, H2 = Ts M, G1 = -M C Ad, G2 = 0, G3 = -M C``. The error
    ``e = x - xhat`` obeys ``e[k] = (P Ad - K C) e[k-1]`` (P = I - BF M C): n - 2 eigenvalues are the
    invariant zeros of (Ad, BF, C) whatever K is, and ``C (P Ad - K C) = -C K C`` shows that the other
    two are the eigenvalues of ``-C K``; K (minimum norm) places them at ``poles``.
    The estimate carries a one-sample delay by construction: delta[k] is the first sample that
    depends on F[k-1], so Fhat[k] estimates F[k-1] (50 us at the paper's Ts).
    Note: after every step C xhat[k] = delta[k], so the innovation delta[k-1] - C xhat[k-1] is
    identically zero and K never acts (the two modes it places are never excited): the estimates
    equal those of the open-loop inverse. That is forced: a square invertible force path has one
    left inverse, z^-1 Gp_F(z)^-1, whose poles are the invariant zeros. Default poles (0, 0), K = 0.
    ``feedback="filtered"`` is the literal reading of Eq. 9 + 12 (the state observer driven by the
    filtered force); there K matters and the loop may be unstable (checked, refused).

``"inverse"`` -- the open-loop inverse-dynamics estimator (the paper's ref. 13): the model simulated
    open loop with the known input plus the inverse of the force path; algebraically the UIO with
    K = 0, with the same force filter.

``"kalman"`` -- steady-state Kalman filter on the state augmented with the force modelled as a random
    walk (``force_model="random_walk"``) or integrated random walk (F, Fdot; default), measurement
    noise ``noise_rms``, process noise ``q_state`` on x and, per axis, on the last force state, set so
    that each axis' -3 dB force bandwidth is the requested one (secant iteration).

Every design is checked (C BF full rank, stability of the complete observer; strong detectability,
i.e. every invariant zero of the sampled force path (Ad, BF, C) inside the unit circle, for "uio" and
"inverse" only: a Kalman filter needs only the detectability of the augmented pair and a stabilising
Riccati solution, which are checked for "kalman") and carries a report (``format_report``). A refusal
names what works on the model: another method (tried) or the identify options of the model's own
identification report that give an invertible model.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from piezo_uio.errors import DesignError, ModelError
from piezo_uio.files.atomic import AtomicWriter
from piezo_uio.model.realization import TRANSFERS, discretize, force_input_matrix, realize

__all__ = [
    "METHODS",
    "DEFAULTS",
    "Observer",
    "design_observer",
    "load_observer",
    "observer_from_dict",
    "invariant_zeros",
    "invariant_zeros_pencil",
    "continuous_invariant_zeros",
    "force_filter",
    "design_report",
    "format_report",
    "run_runtime",
    "steady_state_gain",
    "force_response",
]

METHODS = ("uio", "inverse", "kalman")

#: Default tuning per method (chosen to meet issue 3's targets on the paper model with 5 nm RMS
#: noise, see docs/observer_design_notes.md).
DEFAULTS = {
    "uio": {"bandwidth": 40.0, "filter_order": 3, "filter_kind": "ramp", "poles": (0.0, 0.0)},
    "inverse": {"bandwidth": 40.0, "filter_order": 3, "filter_kind": "ramp"},
    "kalman": {"bandwidth": 25.0, "force_model": "integrated_random_walk", "q_state": 1e-6},
}

#: C BF is refused as rank deficient above this condition number (beyond it M = (C BF)^-1 carries
#: fewer than ~8 significant digits in double precision).
CBF_COND_MAX = 1e8
#: Strong detectability: every invariant zero must satisfy |z| < 1 - ZERO_MARGIN.
ZERO_MARGIN = 1e-9

FORMAT = "piezo_uio.observer"
VERSION = 1
NU = 6  # [y, z, g_yy, g_yz, g_zy, g_zz]


# --------------------------------------------------------------------------------------------------
# Observer container and file I/O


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
    model: dict = field(default_factory=dict)

    @property
    def nw(self) -> int:
        return self.Ao.shape[0]

    @property
    def nu(self) -> int:
        return NU

    @property
    def nout(self) -> int:
        return 4 + self.nx

    @property
    def sizes(self) -> dict:
        return {"nx": self.nx, "nw": self.nw, "nu": NU, "nout": self.nout}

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
            "model": self.model,
            "gains": _jsonable(self.gains),
            "runtime": _jsonable(self.runtime),
            "report": _jsonable(self.report),
        }

    def save(self, path) -> None:
        """Write the observer file atomically (temporary file in the same directory, then rename)."""
        path = os.fspath(path)
        text = json.dumps(self.to_dict(), indent=1, allow_nan=False)
        with AtomicWriter(path, "w", verb="save", fsync=True) as fh:
            fh.write(text)
            fh.write("\n")


def _jsonable(obj):
    """Arrays -> nested lists, complex -> [re, im], numpy scalars -> Python (recursively)."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        if np.iscomplexobj(obj):
            return _jsonable(np.stack([obj.real, obj.imag], axis=-1))
        return obj.tolist()
    if isinstance(obj, (complex, np.complexfloating)):
        return [float(obj.real), float(obj.imag)]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None if math.isnan(obj) else ("inf" if obj > 0 else "-inf")
    return obj


def _model_dict(model) -> dict:
    """The model-file dict of ``model`` (its own ``to_dict`` when it has one)."""
    if isinstance(model, dict):
        return model
    for name in ("to_dict", "as_dict"):
        fn = getattr(model, name, None)
        if callable(fn):
            return fn()
    d = {
        "format": "piezo_uio.model",
        "version": 1,
        "sample_time": float(model.sample_time),
        "dynamics": {
            k: {"num": np.asarray(model.dynamics[k].num, float).tolist(),
                "den": np.asarray(model.dynamics[k].den, float).tolist()}
            for k in TRANSFERS
        },
        "compliance": np.asarray(model.compliance, float).tolist(),
    }
    hyst = getattr(model, "hysteresis", None)
    if hyst:
        d["hysteresis"] = {
            k: {"thresholds": np.asarray(hyst[k].thresholds, float).tolist(),
                "weights": np.asarray(hyst[k].weights, float).tolist()}
            for k in TRANSFERS if k in hyst
        }
    meta = getattr(model, "metadata", None)
    if meta:
        d["metadata"] = _jsonable(dict(meta))
    return d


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
    """Validate an observer-file dict and build the Observer (errors name the key)."""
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
    model = d["model"]
    if not isinstance(model, dict) or "sample_time" not in model:
        raise ModelError(f"{where}: key 'model.sample_time' missing")
    Ts = d.get("sample_time", model["sample_time"])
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
    Bo = _matrix(rt, "Bo", (nw, NU), w)
    Co = _matrix(rt, "Co", (nout, nw), w)
    Do = _matrix(rt, "Do", (nout, NU), w)
    Cp = _matrix(rt, "Cp", (2, nw), w)
    Dp = _matrix(rt, "Dp", (2, 4), w)
    rho = _spectral_radius(Ao)
    if rho >= 1.0 and not allow_unstable:
        raise DesignError(
            f"{w}: key 'Ao' is not stable (spectral radius {rho:.6g} >= 1); the observer would diverge"
        )
    gains = _gains_from_json(d["gains"], where)
    _check_gains(d["method"], gains, nx, where)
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
    from piezo_uio.files.jsonfile import load_json

    path = os.fspath(path)
    d = load_json(path, ModelError, "observer file")  # (no content gives a traceback: jsonfile)
    return observer_from_dict(d, where=path, allow_unstable=allow_unstable)


# --------------------------------------------------------------------------------------------------
# Structural checks


def _spectral_radius(A) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def _check_cbf(plant):
    CBF = plant.C @ plant.BF
    s = np.linalg.svd(CBF, compute_uv=False)
    cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
    if not np.all(np.isfinite(CBF)) or s[0] == 0 or cond > CBF_COND_MAX:
        raise DesignError(
            f"C BF (force -> next displacement, {CBF.tolist()} um/mN) is rank deficient (condition "
            f"number {cond:.3g} > {CBF_COND_MAX:.0e}): the force cannot be reconstructed from one step "
            "of the dynamics (each force must act on its displacement with relative degree one; "
            "check the compliance s_p and the numerator degrees of D_ij)"
        )
    return np.linalg.inv(CBF), cond


def invariant_zeros(Ad, BF, C) -> np.ndarray:
    """Invariant zeros of the square system (Ad, BF, C) with C BF invertible (n - 2 of them).

    A zero z with zero direction (x, u): (Ad - z I) x + BF u = 0, C x = 0. Then u = -M C Ad x and
    P Ad x = z x with x in null(C), P = I - BF M C; since C P = 0, P Ad maps null(C) into itself and
    the zeros are the eigenvalues of N^T P Ad N, N an orthonormal basis of null(C).
    """
    M = np.linalg.inv(C @ BF)
    P = np.eye(Ad.shape[0]) - BF @ M @ C
    N = scipy.linalg.null_space(C)
    return np.linalg.eigvals(N.T @ P @ Ad @ N)


def invariant_zeros_pencil(A, B, C, D=None, continuous=False) -> np.ndarray:
    """Finite generalised eigenvalues of the Rosenbrock pencil [[A - z I, B], [C, D]] (cross-check)."""
    n, m = B.shape
    p = C.shape[0]
    D = np.zeros((p, m)) if D is None else D
    Mp = np.block([[A, B], [C, D]])
    Np = np.zeros_like(Mp)
    Np[:n, :n] = np.eye(n)
    w = scipy.linalg.eigvals(Mp, Np, homogeneous_eigvals=True)
    alpha, beta = w[0], w[1]
    scale = max(np.linalg.norm(Mp, 2), 1.0)
    finite = np.abs(beta) > 1e-10 * np.abs(alpha) + 1e-300
    z = alpha[finite] / beta[finite]
    return z[np.abs(z) < 1e8 * scale]


def continuous_invariant_zeros(model) -> np.ndarray:
    """Invariant zeros of the continuous (A, B E, C) (s-plane), by the same null(C) reduction."""
    r = realize(model)
    BF = r.B @ force_input_matrix(model)
    M = np.linalg.inv(r.C @ BF)
    P = np.eye(r.n) - BF @ M @ r.C
    N = scipy.linalg.null_space(r.C)
    return np.linalg.eigvals(N.T @ P @ r.A @ N)


def _continuous_zero_check(model, zeros, Ts, slow=0.3):
    """Compare the discrete zeros with exp(s Ts) of the continuous ones where |s Ts| < ``slow``.

    ZOH maps poles exactly but zeros only approximately (the error grows with |s Ts|; fast zeros,
    |s Ts| > 1, have no close discrete counterpart). Returns the largest distance for the slow ones.
    """
    try:
        sz = continuous_invariant_zeros(model)
    except np.linalg.LinAlgError:
        return None
    dist = [float(np.min(np.abs(zeros - np.exp(s * Ts)))) for s in sz if abs(s * Ts) < slow]
    return {"continuous_zeros_s": [[float(s.real), float(s.imag)] for s in sz],
            "slow_limit_sTs": slow, "max_distance_slow": max(dist) if dist else 0.0}


def _bad_zeros(zeros):
    """The invariant zeros on or outside the circle |z| = 1 - ZERO_MARGIN (largest first)."""
    return sorted((z for z in zeros if abs(z) >= 1.0 - ZERO_MARGIN), key=lambda q: -abs(q))


def _check_zeros(zeros, Ts, method="uio", alternatives=""):
    """Strong detectability, required by the inverse-dynamics methods ("uio", "inverse") only.

    ``alternatives``: the sentence naming what works instead (see ``_what_works``)."""
    bad = _bad_zeros(zeros)
    if bad:
        desc = ", ".join(_describe_z(z, Ts) for z in bad)
        raise DesignError(
            f"not strongly detectable: invariant zero(s) of (Ad, BF, C) on or outside the unit circle: "
            f"{desc}. The inverse dynamics would be unstable (a non-minimum-phase sampled force path): "
            f"the inverse-dynamics methods (uio, inverse; asked: {method}) cannot be used on this model"
            + (f"; {alternatives}" if alternatives else "")
        )


def _identify_alternatives(model) -> str:
    """Identification candidates of ``model``'s own identify report that are invertible (from
    ``metadata.identification.selection``), as identify options; "" when there are none."""
    meta = getattr(model, "metadata", None) or (model.get("metadata") if isinstance(model, dict) else None) or {}
    sel = (meta.get("identification") or {}).get("selection") if isinstance(meta, dict) else None
    if not isinstance(sel, dict):
        return ""
    ok = [c for c in sel.get("candidates", []) if isinstance(c, dict) and c.get("invertible")]
    ok.sort(key=lambda c: -(c.get("fit_pct") or -1e9))
    if not ok:
        return ""
    opts = [f"`identify --order {c['order']} --method {c['method']}` (max |zero| "
            f"{c['max_zero_abs']:.4f}, fit {c['fit_pct']:.2f} %)" for c in ok[:3]]
    return "re-identifying with " + " or ".join(opts) + " gives an invertible model (identify's report)"


def _what_works(model, noise_rms, method):
    """The sentence of a refusal of ``method`` that names what works: ``--method kalman`` when a
    Kalman design on this model succeeds (it is tried), and the identify options of the model's own
    identification report that give an invertible model."""
    parts = []
    if method != "kalman":
        try:
            design_observer(model, method="kalman", noise_rms=noise_rms)
            parts.append("`design --method kalman` works on this model (checked: detectable augmented pair, "
                         "stabilising Riccati solution, stable observer)")
        except DesignError as exc:
            parts.append(f"`--method kalman` does not work either ({str(exc).split(';')[0]})")
    alt = _identify_alternatives(model)
    meta = getattr(model, "metadata", None) or {}
    tried = isinstance(meta, dict) and isinstance((meta.get("identification") or {}).get("selection"), dict)
    if alt:
        parts.append(alt)
    elif tried:
        parts.append("identify found no invertible order / estimator on its calibration logs (the candidate "
                     "table of the model's identification report)")
    elif method != "kalman":
        parts.append("re-identifying with another `--order` (e.g. 4) or `--method armax` may give an "
                     "invertible model")
    return "; ".join(parts)


def _kalman_alternative(model, noise_rms, bad_zeros) -> str:
    """"; `--method uio` works ..." after a Kalman refusal, when it does (tried)."""
    if bad_zeros:
        return "; the inverse-dynamics methods cannot be used either (not strongly detectable)"
    try:
        design_observer(model, method="uio", noise_rms=noise_rms)
    except DesignError:
        return "; `--method uio` does not work either"
    return "; `design --method uio` works on this model (checked)"


def _check_detectable(Aa, Ca, what="Kalman filter"):
    """PBH test: every eigenvalue of Aa on or outside the unit circle is observable through Ca
    (rank [lambda I - Aa; Ca] = na). That, not strong detectability, is what a Kalman filter needs."""
    na = Aa.shape[0]
    lam = np.linalg.eigvals(Aa)
    scale = max(1.0, float(np.linalg.norm(Aa, 2)))
    bad = []
    for q in lam:
        if abs(q) < 1.0 - 1e-9:
            continue
        Mpbh = np.vstack([q * np.eye(na) - Aa, Ca.astype(complex)])
        sv = np.linalg.svd(Mpbh, compute_uv=False)
        if sv[-1] <= 1e-9 * scale:
            bad.append(q)
    if bad:
        desc = ", ".join(f"z = {q.real:.6g}{q.imag:+.6g}j" for q in bad[:4])
        raise DesignError(
            f"{what}: the augmented pair (Aa, Ca) (state, force model) is not detectable: mode(s) {desc} on or "
            "outside the unit circle are not seen by the displacements (an invariant zero of the force path "
            "at z = 1, or a compliance that hides a force): no steady-state Kalman filter exists"
        )


def _describe_z(z, Ts):
    s = _z_to_s(z, Ts)
    txt = f"z = {z.real:.6g}{z.imag:+.6g}j (|z| = {abs(z):.6g}"
    if s is not None:
        txt += f", s = {s.real:.6g}{s.imag:+.6g}j rad/s"
    return txt + ")"


def _z_to_s(z, Ts):
    z = complex(z)
    if abs(z) < 1e-300:
        return None
    return complex(np.log(z)) / Ts


# --------------------------------------------------------------------------------------------------
# Force filter (Eq. 12 and higher orders)

FILTER_KINDS = ("lowpass", "ramp")


def _filter_chain(order, kind):
    """Output weights c of the chain x_i = (1 + tau s)^-i Fraw, i = 1..order."""
    c = np.zeros(order)
    if kind == "lowpass":  # (1 + tau s)^-N: critically damped, -20 N dB/decade
        c[-1] = 1.0
    elif kind == "ramp":  # (1 + N tau s) / (1 + tau s)^N: DC gain 1 and no ramp lag (H'(0) = 0)
        if order < 2:
            raise DesignError("filter_kind 'ramp' needs filter_order >= 2")
        c[-2] = order
        c[-1] = -(order - 1)
    else:
        raise DesignError(f"filter_kind must be one of {FILTER_KINDS}, got {kind!r}")
    return c


def _filter_mag(x, c):
    """|H(j w)| of the chain filter at normalised frequency x = w tau."""
    p = 1.0 / (1.0 + 1j * np.asarray(x, float))
    return np.abs(sum(ci * p ** (i + 1) for i, ci in enumerate(c)))


def _filter_x3db(c):
    """Normalised -3 dB frequency w tau of the chain filter (|H| crosses 1/sqrt(2) going down)."""
    target = 1.0 / math.sqrt(2.0)
    xs = np.logspace(-6, 6, 2401)
    m = _filter_mag(xs, c)
    idx = np.nonzero(m < target)[0]
    i = int(idx[0])
    lo, hi = xs[i - 1], xs[i]
    for _ in range(80):  # ratio hi/lo from 1.0116 to 1 + 1e-16
        mid = math.sqrt(lo * hi)
        if _filter_mag(mid, c) < target:
            hi = mid
        else:
            lo = mid
    return math.sqrt(lo * hi)


def force_filter(Ts, order=1, kind="lowpass", bandwidth=None, tau=None) -> dict:
    """The force filter as a discrete SISO state space (applied to each axis).

    Continuous prototype (Eq. 12 for order 1): chain x_i' = (x_{i-1} - x_i) / tau, x_0 = Fraw,
    output c . x (``kind="lowpass"``: 1/(1+tau s)^N; ``"ramp"``: (1+N tau s)/(1+tau s)^N).
    Discretised exactly (ZOH, Fraw held over a sample) and read one sample ahead, so that the filter
    has direct feed-through and adds no delay of its own::

        xf[k+1] = Af xf[k] + Bf r[k],   Fhat[k] = Cf xf[k] + Df r[k],   r[k] = Fraw[k-1]

    with Af = Phi, Bf = Gamma, Cf = c Phi, Df = c Gamma; ``Chold = c`` gives the previous output
    Fhat[k-1] = c xf[k] (used to predict a missing sample). tau from ``tau`` or from the -3 dB
    ``bandwidth`` [Hz].
    """
    order = int(order)
    if order < 1 or order > 8:
        raise DesignError(f"filter_order must be 1..8, got {order}")
    c = _filter_chain(order, kind)
    x3 = _filter_x3db(c)
    if tau is None:
        if bandwidth is None or not (bandwidth > 0 and math.isfinite(bandwidth)):
            raise DesignError(f"bandwidth must be a positive number of Hz, got {bandwidth!r}")
        if bandwidth >= 0.5 / Ts:
            raise DesignError(f"bandwidth {bandwidth:g} Hz is not below the Nyquist frequency {0.5 / Ts:g} Hz "
                              f"of Ts = {Ts:g} s")
        tau = x3 / (2 * math.pi * bandwidth)
    tau = float(tau)
    if not (tau > 0 and math.isfinite(tau)):
        raise DesignError(f"tau_f must be a positive number of seconds, got {tau!r}")
    A = (np.eye(order, k=-1) - np.eye(order)) / tau
    b = np.zeros((order, 1))
    b[0, 0] = 1.0 / tau
    Mx = np.zeros((order + 1, order + 1))
    Mx[:order, :order] = A * Ts
    Mx[:order, order:] = b * Ts
    eM = scipy.linalg.expm(Mx)
    Phi, Gam = eM[:order, :order], eM[:order, order:]
    # shape of the prototype, for the report: peak gain and overshoot of the step response
    # (c . x(t) for a unit step; the ramp kind trades an overshoot for no ramp lag)
    xs = np.logspace(-3, 3, 601)
    Mh = np.zeros((order + 1, order + 1))
    Mh[:order, :order] = A * (tau / 100.0)
    Mh[:order, order:] = b * (tau / 100.0)
    eh = scipy.linalg.expm(Mh)  # exact step of tau / 100, iterated over 30 tau
    xh, step = np.zeros(order), np.empty(3000)
    for i in range(3000):
        xh = eh[:order, :order] @ xh + eh[:order, order]
        step[i] = c @ xh
    return {
        "peak_gain": float(np.max(_filter_mag(xs, c))),
        "step_overshoot": float(max(np.max(step) - 1.0, 0.0)),
        "order": order,
        "kind": kind,
        "tau": tau,
        "bandwidth_hz": x3 / (2 * math.pi * tau),
        "Af": Phi,
        "Bf": Gam,
        "Cf": (c @ Phi)[None, :],
        "Df": (c @ Gam)[None, :],
        "Chold": c[None, :],
    }


# --------------------------------------------------------------------------------------------------
# Composition of the runtime form


def _place_lambda(poles):
    """Real 2x2 matrix with the two requested z-plane eigenvalues (a real pair or a conjugate pair)."""
    p = [complex(q) for q in np.atleast_1d(poles)]
    if len(p) == 1:
        p = p * 2
    if len(p) != 2:
        raise DesignError(f"poles: give the 2 output-injection poles (z-plane), got {len(p)}")
    for q in p:
        if not abs(q) < 1.0:
            raise DesignError(f"poles: {q} is not inside the unit circle")
    if abs(p[0].imag) > 0 or abs(p[1].imag) > 0:
        if abs(p[0] - p[1].conjugate()) > 1e-12 * (1 + abs(p[0])):
            raise DesignError(f"poles: complex poles must be a conjugate pair, got {p}")
        a, b = p[0].real, abs(p[0].imag)
        return np.array([[a, b], [-b, a]])
    return np.diag([p[0].real, p[1].real])


def _compose_inverse(plant, K, filt, feedback="raw"):
    """Runtime matrices of the inverse-dynamics observers ("uio", "inverse").

    State w = [a (n), b (2), xf (2 nf)] with, after step k-1,
    a[k] = Ad xhat[k-1] + Bw g[k-1] + K (delta[k-1] - C xhat[k-1]), b[k] = C Ad xhat[k-1] + C Bw g[k-1]
    and xf the filter states (axis-major). Step k, from u = [delta[k], g[k]]::

        Fraw = M (delta - b)              (= Fraw[k-1], Eq. 11)
        Fhat = Cf xf + Df Fraw            (Eq. 12)
        xhat = a + BF Fx                  (Fx = Fraw; feedback="filtered": Fx = Fhat, the paper's
                                           literal loop where the state observer uses the filtered force)
        a+ = (Ad - K C) xhat + K delta + Bw g,   b+ = C Ad xhat + C Bw g,   xf+ = Af xf + Bf Fraw

    Every signal is kept as a pair (map from w, map from u).
    """
    n = plant.n
    Ad, Bw, BF, C = plant.Ad, plant.Bw, plant.BF, plant.C
    M = np.linalg.inv(C @ BF)
    I2 = np.eye(2)
    Af, Bf, Cf, Df, Chold = (np.kron(I2, filt[k]) for k in ("Af", "Bf", "Cf", "Df", "Chold"))
    nf = Af.shape[0]
    nw = n + 2 + nf
    ia, ib, jf = slice(0, n), slice(n, n + 2), slice(n + 2, nw)

    def sel(rows, cols, width):
        m = np.zeros((rows, width))
        m[:, cols] = np.eye(rows)
        return m

    a = (sel(n, ia, nw), np.zeros((n, NU)))
    bb = (sel(2, ib, nw), np.zeros((2, NU)))
    xf = (sel(nf, jf, nw), np.zeros((nf, NU)))
    delta = (np.zeros((2, nw)), sel(2, slice(0, 2), NU))
    g = (np.zeros((4, nw)), sel(4, slice(2, 6), NU))
    fraw = (M @ (delta[0] - bb[0]), M @ (delta[1] - bb[1]))
    fhat = (Cf @ xf[0] + Df @ fraw[0], Cf @ xf[1] + Df @ fraw[1])
    fx = fraw if feedback == "raw" else fhat
    xhat = (a[0] + BF @ fx[0], a[1] + BF @ fx[1])
    AK = Ad - K @ C
    a_next = [AK @ xhat[i] + K @ delta[i] + Bw @ g[i] for i in range(2)]
    b_next = [C @ Ad @ xhat[i] + C @ Bw @ g[i] for i in range(2)]
    xf_next = [Af @ xf[i] + Bf @ fraw[i] for i in range(2)]
    Ao = np.vstack([a_next[0], b_next[0], xf_next[0]])
    Bo = np.vstack([a_next[1], b_next[1], xf_next[1]])
    Co = np.vstack([fhat[0], C @ xhat[0], xhat[0]])
    Do = np.vstack([fhat[1], C @ xhat[1], xhat[1]])
    # prediction of a missing delta[k]: the force held at the last filtered estimate,
    # delta_pred = b + C BF Fhat[k-1] (then Fraw[k-1] = Fhat[k-1])
    Cp = bb[0] + (C @ BF) @ Chold @ xf[0]
    Dp = np.zeros((2, 4))
    return Ao, Bo, Co, Do, Cp, Dp, M


def _kalman_augmented(plant, force_model):
    n = plant.n
    Ts = plant.Ts
    if force_model == "random_walk":
        na = 2
        Aa = np.block([[plant.Ad, plant.BF], [np.zeros((2, n)), np.eye(2)]])
    elif force_model == "integrated_random_walk":
        na = 4
        Aa = np.block([
            [plant.Ad, plant.BF, np.zeros((n, 2))],
            [np.zeros((2, n)), np.eye(2), Ts * np.eye(2)],
            [np.zeros((2, n)), np.zeros((2, 2)), np.eye(2)],
        ])
    else:
        raise DesignError(f"force_model must be 'random_walk' or 'integrated_random_walk', got {force_model!r}")
    Ba = np.vstack([plant.Bw, np.zeros((na, 4))])
    Ca = np.hstack([plant.C, np.zeros((2, na))])
    return Aa, Ba, Ca, na


def _kalman_gain(Aa, Ca, Q, R):
    try:
        Pp = scipy.linalg.solve_discrete_are(Aa.T, Ca.T, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"Kalman filter: the Riccati equation has no stabilising solution ({exc})") from exc
    S = Ca @ Pp @ Ca.T + R
    L = Pp @ Ca.T @ np.linalg.inv(S)
    return L, Pp


def _compose_kalman(plant, Aa, Ba, Ca, L):
    """Predictor state w = xa[k|k-1]; update xa[k|k] = w + L (delta - Ca w); output from xa[k|k]."""
    n = plant.n
    na_tot = Aa.shape[0]
    Sd = np.hstack([np.eye(2), np.zeros((2, 4))])
    Sg = np.hstack([np.zeros((4, 2)), np.eye(4)])
    IL = np.eye(na_tot) - L @ Ca
    Ao = Aa @ IL
    Bo = Aa @ L @ Sd + Ba @ Sg
    U_w, U_u = IL, L @ Sd  # xa[k|k] = U_w w + U_u u
    Co = np.zeros((4 + n, na_tot))
    Do = np.zeros((4 + n, NU))
    Co[:2] = U_w[n:n + 2]
    Do[:2] = U_u[n:n + 2]
    Co[2:4] = plant.C @ U_w[:n]
    Do[2:4] = plant.C @ U_u[:n]
    Co[4:] = U_w[:n]
    Do[4:] = U_u[:n]
    Cp = Ca.copy()
    Dp = np.zeros((2, 4))
    return Ao, Bo, Co, Do, Cp, Dp


# --------------------------------------------------------------------------------------------------
# Analysis: steady-state gain, force response, noise gain, report


def _plant_tf(plant, z):
    """Gp_F(z), Gp_g(z) of the discrete plant."""
    X = np.linalg.solve(z * np.eye(plant.n) - plant.Ad, np.hstack([plant.BF, plant.Bw]))
    G = plant.C @ X
    return G[:, :2], G[:, 2:]


def _obs_tf(Ao, Bo, Co, Do, z, rows=slice(0, 2)):
    return Co[rows] @ np.linalg.solve(z * np.eye(Ao.shape[0]) - Ao, Bo) + Do[rows]


def steady_state_gain(obs_or_mats, plant):
    """(F -> Fhat, g -> Fhat) of plant + observer at z = 1 (should be I and 0)."""
    Ao, Bo, Co, Do = _mats(obs_or_mats)
    GF, Gg = _plant_tf(plant, 1.0)
    Go = _obs_tf(Ao, Bo, Co, Do, 1.0)
    return Go[:, :2] @ GF, Go[:, :2] @ Gg + Go[:, 2:]


def force_response(obs_or_mats, plant, freqs_hz):
    """F -> Fhat (len(f), 2, 2) of plant + observer on the unit circle at ``freqs_hz``."""
    Ao, Bo, Co, Do = _mats(obs_or_mats)
    z = np.exp(2j * math.pi * np.atleast_1d(np.asarray(freqs_hz, dtype=float)) * plant.Ts)
    # stacked solves, one (n x n) system per frequency
    GF = plant.C @ np.linalg.solve(z[:, None, None] * np.eye(plant.n) - plant.Ad, plant.BF)
    Xo = np.linalg.solve(z[:, None, None] * np.eye(Ao.shape[0]) - Ao, Bo[:, :2])
    Go = Co[:2] @ Xo + Do[:2, :2]
    return Go @ GF


def _mats(o):
    if isinstance(o, Observer):
        return o.Ao, o.Bo, o.Co, o.Do
    return o[:4]


def _bandwidth(mats, plant):
    """Per-axis -3 dB frequency [Hz] of |F_i -> Fhat_i| (first crossing below 1/sqrt(2))."""
    nyq = 0.5 / plant.Ts
    fs = np.logspace(-1, math.log10(nyq), 600)
    T = force_response(mats, plant, fs)
    target = 1.0 / math.sqrt(2.0)
    bw = []
    for i in range(2):
        mag = np.abs(T[:, i, i])
        idx = np.nonzero(mag < target)[0]
        if idx.size == 0:
            bw.append(nyq)
            continue
        j = int(idx[0])
        if j == 0:
            bw.append(float(fs[0]))
            continue
        lo, hi = fs[j - 1], fs[j]
        for _ in range(60):
            mid = math.sqrt(lo * hi)
            if abs(force_response(mats, plant, [mid])[0, i, i]) < target:
                hi = mid
            else:
                lo = mid
        bw.append(math.sqrt(lo * hi))
    return bw


def _noise_gain(Ao, Bo, Co, Do):
    """RMS of (Fhat, delta_hat) per unit RMS white noise on both displacement channels [mN/um]."""
    Bn = Bo[:, :2]
    X = scipy.linalg.solve_discrete_lyapunov(Ao, Bn @ Bn.T)
    Cn = Co[:4]
    Dn = Do[:4, :2]
    var = np.diag(Cn @ X @ Cn.T + Dn @ Dn.T)
    return np.sqrt(np.maximum(var, 0.0))


def _pole_rows(z, Ts):
    rows = []
    for q in sorted(np.atleast_1d(z), key=lambda v: (-abs(v), -v.imag)):
        s = _z_to_s(q, Ts)
        row = {"z": [float(q.real), float(q.imag)], "abs_z": float(abs(q))}
        if s is None:
            row.update({"s": None, "freq_hz": None, "damping": None, "time_constant_s": 0.0})
        else:
            wn = abs(s)
            row.update({
                "s": [float(s.real), float(s.imag)],
                "freq_hz": float(wn / (2 * math.pi)),
                "damping": float(-s.real / wn) if wn > 0 else 1.0,
                "time_constant_s": float(-1.0 / s.real) if s.real < 0 else None,  # None: no decay
            })
        rows.append(row)
    return rows


def design_report(obs_mats, plant, zeros, cbf_cond, noise_rms, extra=None) -> dict:
    """The design report (JSON-able dict); see ``format_report``."""
    Ao, Bo, Co, Do = obs_mats
    Ts = plant.Ts
    eig = np.linalg.eigvals(Ao)
    rho = float(np.max(np.abs(eig)))
    stable = rho < 1.0
    rep = {
        "sample_time": Ts,
        "stable": bool(stable),
        "spectral_radius": rho,
        "stability_margin": 1.0 - rho,
        "observer_poles": _pole_rows(eig, Ts),
        "invariant_zeros": _pole_rows(zeros, Ts),
        "cbf_condition_number": cbf_cond,
    }
    if stable:
        ssF, ssg = steady_state_gain((Ao, Bo, Co, Do), plant)
        ng = _noise_gain(Ao, Bo, Co, Do)
        rep.update({
            "steady_state_gain": ssF.tolist(),
            "steady_state_gain_error": float(np.max(np.abs(ssF - np.eye(2)))),
            "steady_state_g_to_force": float(np.max(np.abs(ssg))),
            "force_bandwidth_hz": _bandwidth((Ao, Bo, Co, Do), plant),
            "force_noise_gain_mN_per_nm": (ng[:2] / 1000.0).tolist(),
            "displacement_noise_gain": ng[2:4].tolist(),
            "noise_rms_um": noise_rms,
            "expected_force_noise_rms_mN": (ng[:2] * noise_rms).tolist(),
        })
    else:
        rep.update({
            "steady_state_gain": None,
            "force_bandwidth_hz": None,
            "force_noise_gain_mN_per_nm": None,
            "noise_rms_um": noise_rms,
            "expected_force_noise_rms_mN": None,
        })
    if extra:
        rep.update(extra)
    return rep


def format_report(report: dict) -> str:
    """Human-readable text of a design report (verdict line first; see :mod:`piezo_uio.observer.report`)."""
    from piezo_uio.observer.report import format_design_report

    return format_design_report(report)


# --------------------------------------------------------------------------------------------------
# Design entry point


def design_observer(model, method="auto", bandwidth=None, noise_rms=0.005, filter_order=None,
                    tau_f=None, poles=None, filter_kind=None, force_model=None, q_state=None,
                    feedback="raw", allow_unstable=False) -> Observer:
    """Design an observer for ``model`` (any object with the ``Model`` attributes).

    method: "uio" | "inverse" | "kalman" (module doc), or "auto": "uio" when the model is strongly
        detectable, else "kalman" (report["method_choice"] says which and why).
    bandwidth [Hz]: force bandwidth (the force filter's -3 dB frequency for "uio"/"inverse", the
        Kalman force process noise for "kalman"); default ``DEFAULTS[method]``.
    noise_rms [um]: displacement sensor noise (Kalman R; reported force noise).
    filter_order, filter_kind: force filter (1 = Eq. 12; "lowpass" (1+tau s)^-N, "ramp"
        (1+N tau s)/(1+tau s)^N, no ramp lag; order 1 is always "lowpass").
    tau_f [s]: the filter time constant given literally (overrides bandwidth; the paper uses Ts);
        without filter_order it means the paper's first-order filter (Eq. 12).
        For "kalman", tau_f sets the bandwidth 1 / (2 pi tau_f).
    poles: the two output-injection error poles of "uio" (z-plane; default (0, 0): K = 0; with the
        default raw feedback K does not change the estimates, see the module doc).
    force_model: "random_walk" | "integrated_random_walk" (Kalman; default the latter).
    q_state: Kalman process noise on the plant state, as a variance per sample [um^2]
        (model uncertainty; default 1e-6).
    feedback: "raw" (default: the state observer uses the unfiltered inverse-dynamics force) or
        "filtered" (the literal Eq. 9 + 12 loop), for "uio" / "inverse".
    allow_unstable: return (with report["stable"] False) instead of raising when the complete
        observer is unstable.
    """
    if method not in METHODS + ("auto",):
        raise DesignError(f"method must be one of {METHODS + ('auto',)}, got {method!r}")
    if isinstance(model, (str, os.PathLike)):
        from piezo_uio.model.loader import load_model

        model = load_model(model)
    if not (noise_rms is not None and noise_rms > 0 and math.isfinite(noise_rms)):
        raise DesignError(f"noise_rms must be a positive number of um, got {noise_rms!r}")
    defaults = DEFAULTS.get(method)
    plant = discretize(model)
    n = plant.n
    M, cbf_cond = _check_cbf(plant)
    zeros = invariant_zeros(plant.Ad, plant.BF, plant.C)
    bad_zeros = _bad_zeros(zeros)
    auto_note = None
    if method == "auto":  # the paper's UIO where it can work, else the Kalman filter (which needs less)
        method = "kalman" if bad_zeros else "uio"
        auto_note = ("method auto -> " + method + (": the model is strongly detectable" if not bad_zeros else
                     ": the model is not strongly detectable (max |invariant zero| "
                     f"{abs(bad_zeros[0]):.4f}), the inverse-dynamics methods cannot be used"))
        defaults = DEFAULTS[method]
    if method in ("uio", "inverse") and bad_zeros:
        # strong detectability is needed by the inverse-dynamics methods only; the refusal names what works
        _check_zeros(zeros, plant.Ts, method, _what_works(model, noise_rms, method))
    extra = {"method": method, "strongly_detectable": not bad_zeros}
    if auto_note:
        extra["method_choice"] = auto_note
    if bad_zeros:
        extra["note"] = ("not strongly detectable (invariant zero(s) " + ", ".join(
            _describe_z(z, plant.Ts) for z in bad_zeros) + "): the inverse-dynamics methods cannot be used; "
            "the Kalman filter needs only the detectability of the augmented pair, checked")
    if method in ("uio", "inverse"):
        if filter_order is None:  # a literal tau_f means the paper's first-order Eq. 12
            order = 1 if tau_f is not None else defaults["filter_order"]
        else:
            order = int(filter_order)
        if filter_kind is None:
            kind = defaults["filter_kind"] if order >= 2 else "lowpass"
        else:
            kind = filter_kind
        bw = defaults["bandwidth"] if (bandwidth is None and tau_f is None) else bandwidth
        filt = force_filter(plant.Ts, order=order, kind=kind, bandwidth=bw, tau=tau_f)
        if method == "uio":
            lam = _place_lambda(defaults["poles"] if poles is None else poles)
            K = -np.linalg.pinv(plant.C) @ lam  # -C K = lam (minimum-norm K)
        else:
            if poles is not None:
                raise DesignError("poles: the open-loop inverse has no output injection (K = 0)")
            K = np.zeros((n, 2))
        if feedback not in ("raw", "filtered"):
            raise DesignError(f"feedback must be 'raw' or 'filtered', got {feedback!r}")
        Ao, Bo, Co, Do, Cp, Dp, M = _compose_inverse(plant, K, filt, feedback)
        gains = {
            "K": K, "H1": M, "H2": plant.Ts * M, "G1": -M @ plant.C @ plant.Ad,
            "G2": np.zeros((2, n)), "G3": -M @ plant.C, "M": M, "feedback": feedback,
            "Ad": plant.Ad, "Bw": plant.Bw, "BF": plant.BF, "C": plant.C,
            "filter": {k: filt[k] for k in ("order", "kind", "tau", "bandwidth_hz", "peak_gain",
                                             "step_overshoot", "Af", "Bf", "Cf", "Df", "Chold")},
            "definitions": "delta'[k] = (delta[k] - delta[k-1]) / Ts; beta[k-1] = Bw g[k-1]; "
                           "Fraw[k-1] = H1 delta[k-1] + H2 delta'[k] + G1 xhat[k-1] + G3 beta[k-1]; "
                           "xhat[k] = Ad xhat[k-1] + beta[k-1] + BF Fx + K (delta[k-1] - C xhat[k-1]) with "
                           "Fx = Fraw[k-1] (feedback 'raw') or Fhat[k] (feedback 'filtered'); "
                           "filter: xf[k+1] = Af xf[k] + Bf Fraw[k-1], Fhat[k] = Cf xf[k] + Df Fraw[k-1] (per axis)",
        }
        extra["filter"] = (f"order {order} {kind}, tau_f = {filt['tau']:.6g} s "
                           f"({filt['tau'] / plant.Ts:.4g} Ts), -3 dB at {filt['bandwidth_hz']:.4g} Hz, "
                           f"peak gain {filt['peak_gain']:.3f}, step overshoot {100 * filt['step_overshoot']:.1f} %")
        extra["structure"] = ("native discrete-time inverse dynamics, Fraw[k-1] from delta[k] "
                              "(one-sample delay), " + ("filter on the output" if feedback == "raw" else
                              "filtered force fed back into the state observer (literal Eq. 9 + 12)"))
        extra["feedback"] = feedback
        if method == "uio":
            extra["injection_poles"] = _pole_rows(np.linalg.eigvals(lam), plant.Ts)
    else:
        fm = defaults["force_model"] if force_model is None else force_model
        Aa, Ba, Ca, na = _kalman_augmented(plant, fm)
        try:
            _check_detectable(Aa, Ca)
        except DesignError as exc:
            raise DesignError(f"{exc}{_kalman_alternative(model, noise_rms, bad_zeros)}") from None
        R = noise_rms ** 2 * np.eye(2)
        qx = defaults["q_state"] if q_state is None else float(q_state)
        if not (qx >= 0 and math.isfinite(qx)):
            raise DesignError(f"q_state must be a non-negative variance [um^2], got {q_state!r}")
        bw_req = defaults["bandwidth"] if bandwidth is None else bandwidth
        if tau_f is not None:
            bw_req = 1.0 / (2 * math.pi * tau_f)
        if not (isinstance(bw_req, (int, float)) and math.isfinite(bw_req) and 0 < bw_req < 0.5 / plant.Ts):
            raise DesignError(f"bandwidth must be a positive number of Hz below the Nyquist frequency "
                              f"{0.5 / plant.Ts:g} Hz, got {bw_req!r}")

        def build(q):
            Q = np.zeros_like(Aa)
            Q[:n, :n] = qx * np.eye(n)
            Q[n + na - 2:, n + na - 2:] = np.diag(np.broadcast_to(q, (2,)))
            L, _ = _kalman_gain(Aa, Ca, Q, R)
            return L, Q, _compose_kalman(plant, Aa, Ba, Ca, L)

        try:
            q = _tune_kalman(build, plant, bw_req)
        except DesignError as exc:
            raise DesignError(f"{exc}{_kalman_alternative(model, noise_rms, bad_zeros)}") from None
        L, Q, (Ao, Bo, Co, Do, Cp, Dp) = build(q)
        gains = {"L": L, "Aa": Aa, "Ba": Ba, "Ca": Ca, "Q": Q, "R": R, "force_model": fm,
                 "q_force": np.asarray(q), "q_state": qx, "M": M,
                 "definitions": "xa = [x, F] (random walk) or [x, F, Fdot]; w = xa[k|k-1]; "
                                "xa[k|k] = w + L (delta[k] - Ca w); xa[k+1|k] = Aa xa[k|k] + Ba g[k]; "
                                "Fhat[k] = F[k|k]"}
        extra["force_model"] = fm
        extra["structure"] = (f"steady-state Kalman filter, force {fm}, q_F = {q[0]:.4g}, {q[1]:.4g} per sample, "
                              f"R = ({noise_rms:g} um)^2 I, q_x = {qx:g}")
        extra["requested_bandwidth_hz"] = bw_req
    extra["cbf"] = (plant.C @ plant.BF).tolist()
    extra["invariant_zeros_continuous_check"] = _continuous_zero_check(model, zeros, plant.Ts)
    rep = design_report((Ao, Bo, Co, Do), plant, zeros, cbf_cond, noise_rms, extra)
    if not rep["stable"] and not allow_unstable:
        raise DesignError(
            f"the complete discrete-time observer ({method}, state + filter, {Ao.shape[0]} states) is "
            f"unstable: spectral radius {rep['spectral_radius']:.6g} >= 1; pass allow_unstable=True "
            "to obtain it anyway for a report"
        )
    return Observer(method=method, Ts=plant.Ts, nx=n, Ao=Ao, Bo=Bo, Co=Co, Do=Do, Cp=Cp, Dp=Dp,
                    gains=gains, report=rep, model=_model_dict(model))


def _tune_kalman(build, plant, bw_req):
    """Per-axis force process noise (q_Fy, q_Fz) such that each axis' -3 dB force bandwidth is
    ``bw_req`` Hz: a secant iteration on log(bandwidth) against log(q), axis by axis (the axes are
    nearly decoupled), stopped at 0.1 % relative bandwidth error.
    """
    nyq = 0.5 / plant.Ts
    if not (bw_req is not None and 0 < bw_req < 0.5 * nyq):
        raise DesignError(f"bandwidth must be in (0, {0.5 * nyq:g}) Hz for the Kalman filter, got {bw_req!r}")

    def bw_of(logq):
        _, _, mats = build(10.0 ** logq)
        if _spectral_radius(mats[0]) >= 1.0:
            raise DesignError("Kalman filter: unstable steady-state filter (numerical failure)")
        return np.log10(np.asarray(_bandwidth(mats[:4], plant)))

    target = math.log10(bw_req)
    logq = np.array([-8.0, -8.0])
    slope = np.array([0.25, 0.25])  # d log(bw) / d log(q): 1/4 for a random walk seen through noise
    b = bw_of(logq)
    for _ in range(60):
        err = target - b
        if np.all(np.abs(err) < 4.3e-4):  # 0.1 % in bandwidth
            return 10.0 ** logq
        step = np.clip(err / slope, -3.0, 3.0)
        new_logq = logq + step
        if np.any(new_logq > 6) or np.any(new_logq < -30):
            break
        nb = bw_of(new_logq)
        moved = np.abs(step) > 1e-9
        est = np.where(moved, (nb - b) / np.where(moved, step, 1.0), slope)
        slope = np.where((est > 0.02) & (est < 2.0), est, slope)
        logq, b = new_logq, nb
    raise DesignError(f"Kalman filter: could not reach a force bandwidth of {bw_req:g} Hz "
                      f"(reached {10 ** b[0]:.4g}, {10 ** b[1]:.4g} Hz)")


# --------------------------------------------------------------------------------------------------
# Runtime loop (numpy) of the runtime form


def run_runtime(observer: Observer, delta, g) -> dict:
    """Run the runtime form ``w[k+1] = Ao w + Bo u``, ``out = Co w + Do u`` over (N, 2), (N, 4).

    A non-finite delta[k] (any component, or one beyond ``limits.INPUT_LIMIT``) is replaced by
    ``Cp w[k] + Dp g[k]``; a non-finite g[k]
    (any component) by the last finite g (zeros before the first), and that held g is what the
    prediction uses. Returns F_hat (N, 2), delta_hat (N, 2), x_hat (N, nx), delta_replaced (N,),
    g_held (N,) and u (N, 6), the inputs actually used.
    """
    delta = np.array(delta, dtype=float)
    g = np.array(g, dtype=float)
    N = delta.shape[0]
    if delta.shape != (N, 2) or g.shape != (N, 4):
        raise ValueError(f"delta must be (N, 2) and g (N, 4); got {delta.shape}, {g.shape}")
    from piezo_uio.limits import INPUT_LIMIT

    g_held = ~np.all(np.isfinite(g), axis=1)
    if np.any(g_held):
        last = np.zeros(4)
        for k in range(N):
            if g_held[k]:
                g[k] = last
            else:
                last = g[k]
    with np.errstate(invalid="ignore"):  # (NaN compared)
        d_rep = ~np.all(np.abs(delta) <= INPUT_LIMIT, axis=1)  # beyond the input bound: as NaN (C++ step)
    Ao, Bo, Co, Do, Cp, Dp = (observer.Ao, observer.Bo, observer.Co, observer.Do, observer.Cp, observer.Dp)
    u = np.hstack([np.where(d_rep[:, None], 0.0, delta), g])
    BoU = u @ Bo.T
    Bd = Bo[:, :2]
    W = np.empty((N, observer.nw))
    w = np.zeros(observer.nw)
    for k in range(N):
        W[k] = w
        if d_rep[k]:
            dk = Cp @ w + Dp @ u[k, 2:]
            u[k, :2] = dk
            w = Ao @ w + BoU[k] + Bd @ dk
        else:
            w = Ao @ w + BoU[k]
    out = W @ Co.T + u @ Do.T
    return {"F_hat": out[:, :2], "delta_hat": out[:, 2:4], "x_hat": out[:, 4:],
            "delta_replaced": d_rep, "g_held": g_held, "u": u}
