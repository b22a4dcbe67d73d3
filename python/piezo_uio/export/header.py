"""Export one designed observer as a C++ header of constexpr parameters, for firmware builds.

    from piezo_uio.observer.file import load_observer
    from piezo_uio.export.header import export_header
    export_header(load_observer("obs.json"), "observer_params.hpp", scalar="float")

(the CLI: ``piezo-uio export-header OBS.json -o observer_params.hpp [--scalar float|double]``).

The header defines, in ``namespace piezo_uio_params`` (row-major arrays, units of
docs/ARCHITECTURE.md: s, V, um, mN)::

    using Scalar = float | double;
    kTs [s], kMethod, kNw, kNx, kNu (6), kNout (4 + nx), kNh (most hysterons of one PI)
    kSettleSamples, kVoltageRange[4] [V] (Uy lo, hi, Uz lo, hi): the start at rest of the C API
      (#define PIEZO_UIO_PARAMS_HAS_INITIAL_STATE 1)
    kAo[kNw * kNw], kBo[kNw * kNu], kCo[kNout * kNw], kDo[kNout * kNu], kCp[2 * kNw], kDp[2 * 4]
    kPiCount[4], kPiThresholds[4][kNh] [V], kPiWeights[4][kNh] [um/V]   (transfers yy, yz, zy, zz;
                                                              entries past kPiCount[t] are padding)

and the sparsity structure of the stacked step matrix S = [Ao Bo; Co(0:4) Do(0:4)] ((kNw + 4) x
(kNw + 6), the one product of the C API's step), compressed by rows (CSR: exact zeros left out)::

    #define PIEZO_UIO_PARAMS_HAS_SPARSE 1
    kSpRows (kNw + 4), kSpCols (kNw + 6), kSpNnz,
    kSpRowStart[kSpRows + 1], kSpColIndex[kSpNnz], kSpValue[kSpNnz]
      (row i: S[i, kSpColIndex[k]] = kSpValue[k] for kSpRowStart[i] <= k < kSpRowStart[i + 1])

plus the method and the named gains of the design as comments.

When the model's front end is not a classical PI on every transfer (model file version 2:
``api``, ``preisach``, ``everett``, ``creep``; docs/hysteresis.md) the header also carries it (numbers
and fixed identifiers only)::

    #define PIEZO_UIO_PARAMS_HAS_FRONT_END 1
    kFeKind[4] (1 pi, 2 api, 3 preisach, 4 everett: piezo_uio::HysteresisKind), kNp (most Preisach cells), kNc
    (most creep modes), kPolyCount[4], kPoly[4][3] [um/V^p], kPreisachCells[4],
    kPreisachEdges[4][kNp + 1] [V], kPreisachWeights[4][kNp (kNp + 1) / 2] [um],
    kCreepCount[4], kCreepRate[4][kNc] (b_m = 1 - exp(-Ts / tau_m), computed here in double),
    kCreepGain[4][kNc]

and, only when a transfer is of kind everett (so that other headers are unchanged)::

    #define PIEZO_UIO_PARAMS_HAS_EVERETT 1
    kNe (most everett cells), kEverettCells[4], kEverettEdges[4][kNe + 1] [V],
    kEverettWeights[4][kNe (kNe + 1) / 2] [um], kEverettLinear[4] [um/V]

and kPiCount[t] is 0 for a Preisach or everett transfer (kNh may then be 0). cpp/include/piezo_uio/exported_observer.hpp
configures piezo_uio::FrontEnd<Scalar, kNh, kNp, kNc, kNe> from it (no storage for a kind of size 0). The runtime it describes is the one of
``piezo_uio::Observer`` (u = [y, z, g_yy, g_yz, g_zy, g_zz]; out = Co w + Do u; w <- Ao w + Bo u).
cpp/include/piezo_uio/exported_observer.hpp configures an Observer from it; cpp/src/piezo_uio_c.h is the C API.

``basis="schur"`` writes the same observer in the real Schur basis of Ao (w = T w', T orthogonal:
Ao' = T' Ao T, Bo' = T' Bo, Co' = Co T, Cp' = Cp T). The input-output behaviour is unchanged (exactly
in exact arithmetic); it is offered for fixed-point or float targets where rounding in the original
basis matters. The default keeps the design's basis (bit-for-bit the matrices of the observer file).
"""

from __future__ import annotations

import math
import os
import re

import numpy as np

from piezo_uio.errors import PiezoUIOError
from piezo_uio.files.atomic import AtomicWriter
from piezo_uio.limits import HEADER_MAX_BYTES
from piezo_uio.model.conventions import CELL_KINDS, KIND_CODE, RUNTIME_INPUTS, TRANSFERS
from piezo_uio.runtime.front_end import front_end_spec, is_classical_pi, model_front_end

__all__ = ["export_header", "render_header", "SCALARS", "BASES"]

SCALARS = ("float", "double")
BASES = ("design", "schur")
NAMESPACE = "piezo_uio_params"
#: Gains with at most this many entries are written in full in the comments; larger ones by shape.
_GAIN_COMMENT_MAX = 64


def _literal(v: float, scalar: str) -> str:
    if scalar == "float":
        with np.errstate(over="ignore"):  # (an overflow is the error below, not a numpy warning)
            f = float(np.float32(v))
        if not math.isfinite(f):
            raise PiezoUIOError(f"value {float(v)!r} overflows single precision (--scalar double keeps it)")
        s = format(f, ".9g")  # 9 significant digits: reads back as exactly this float32
        if "." not in s and "e" not in s and "inf" not in s:
            s += ".0"
        return s + "f"
    if not math.isfinite(float(v)):
        raise PiezoUIOError(f"value {v!r} is not a finite double")
    s = repr(float(v))
    if "." not in s and "e" not in s:
        s += ".0"
    return s


def _check_configures(spec, scalar: str, Ts: float, where: str) -> None:
    """The checks of the C++ ``configure`` of each operator (prandtl_ishlinskii, asymmetric_pi, preisach,
    everett, creep) on the values as the header writes them, rounded to ``scalar``: every value finite,
    thresholds >= 0 and edges strictly increasing, creep rates 1 - exp(-Ts / tau) in (0, 1]. A header
    whose firmware configure would refuse it is not written (PiezoUIOError naming ``where`` and the key)."""
    dt = np.float32 if scalar == "float" else np.float64

    def cast(a):
        with np.errstate(over="ignore", under="ignore"):
            return np.atleast_1d(np.asarray(a, dtype=float)).astype(dt)

    def fail(path, msg):
        raise PiezoUIOError(f"{where}: {path}: {msg} in {scalar}; the firmware's configure would refuse this "
                            f"header" + (" (--scalar double keeps it)" if scalar == "float" else ""))

    for key in TRANSFERS:
        e, path = spec[key], f"hysteresis.{key}"
        if e.kind in CELL_KINDS:
            name, grid = "edges", e.edges
            values = {"edges": e.edges, "weights": e.weights, "linear": e.linear}
        else:
            name, grid = "thresholds", e.thresholds
            values = {"thresholds": e.thresholds, "weights": e.weights}
            if e.kind == "api":
                values["poly"] = e.poly
        for k, v in values.items():
            bad = np.flatnonzero(~np.isfinite(cast(v)))
            if bad.size:
                fail(f"{path}.{k}[{bad[0]}]", f"{float(np.atleast_1d(v)[bad[0]])!r} overflows")
        g = cast(grid)
        same = np.flatnonzero(np.diff(g) <= 0)
        if same.size:
            i = int(same[0]) + 1
            fail(f"{path}.{name}[{i}]", f"{float(grid[i - 1])!r} and {float(grid[i])!r} V are one value")
        if e.creep is not None:
            tau = e.creep.time_constants
            rate = cast(-np.expm1(-Ts / tau))
            bad = np.flatnonzero(~((rate > 0) & (rate <= 1)))
            if bad.size:
                fail(f"{path}.creep.time_constants[{bad[0]}]", f"{float(tau[bad[0]])!r} s gives the creep rate "
                     f"1 - exp(-Ts / tau) = {float(rate[bad[0]])!r}, not in (0, 1]")


def _c_array(decl: str, items: list[str], per_line: int, pad: str) -> list[str]:
    """``decl = {items...};`` wrapped ``per_line`` items a line; an empty array gets one ``pad`` entry."""
    lines = [f"{decl} = {{"]
    for i in range(0, len(items), per_line):
        lines.append("    " + ", ".join(items[i:i + per_line]) + ",")
    if not items:
        lines.append(f"    {pad},  // (empty: one padding entry, C++ has no zero-size arrays)")
    lines.append("};")
    return lines


def _array(name: str, a: np.ndarray, scalar: str, dims: str, per_line: int = 6) -> list[str]:
    items = [_literal(v, scalar) for v in np.asarray(a, dtype=float).reshape(-1)]
    return _c_array(f"inline constexpr Scalar {name}[{dims}]", items, per_line, "Scalar(0)")


def _int_array(name: str, values, dims: str, per_line: int = 16) -> list[str]:
    items = [str(int(v)) for v in values]
    return _c_array(f"inline constexpr int {name}[{dims}]", items, per_line, "0")


def _stacked_csr(Ao, Bo, Co, Do, scalar: str):
    """CSR of S = [Ao Bo; Co(0:4) Do(0:4)]: (row_start, col_index, value). The zeros left out are the
    entries that are exactly zero in the exported scalar (as the dense arrays are written)."""
    S = np.block([[Ao, Bo], [Co[:4], Do[:4]]])
    if scalar == "float":
        S = S.astype(np.float32).astype(float)
    row_start, cols, vals = [0], [], []
    for r in S:
        nz = np.flatnonzero(r != 0.0)
        cols.extend(int(j) for j in nz)
        vals.extend(float(r[j]) for j in nz)
        row_start.append(len(cols))
    return row_start, cols, np.asarray(vals, dtype=float)


_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,63}")
_FILE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]{0,127}")


def _ident(text) -> str | None:
    """``text`` when it is a plain identifier (the only text from a file that reaches the header), else None."""
    return text if isinstance(text, str) and _IDENT.fullmatch(text) else None


def _gain_comments(gains, prefix="", depth=0) -> list[str]:
    """Comment lines naming the gains: only identifiers (keys, string values such as "raw") and numbers
    formatted here reach the header; anything else is left out, said so in words of our own."""
    out = []
    if not isinstance(gains, dict) or depth > 4:
        return out
    for key, val in gains.items():
        if _ident(key) is None:
            out.append(f"//   {prefix}(a gain whose name is not an identifier: left out)")
            continue
        name = f"{prefix}{key}"
        if isinstance(val, dict):
            out.extend(_gain_comments(val, prefix=f"{name}.", depth=depth + 1))
            continue
        if isinstance(val, str):
            out.append(f"//   {name}: {val}" if _ident(val) else f"//   {name}: (text: left out)")
            continue
        try:
            a = np.asarray(val, dtype=float)
        except (TypeError, ValueError, OverflowError):
            out.append(f"//   {name}: (not numeric: left out)")
            continue
        if a.ndim == 0:
            out.append(f"//   {name} = {float(a):.9g}")
        elif a.size <= _GAIN_COMMENT_MAX:
            rows = a.reshape(a.shape[0], -1) if a.ndim > 1 else a.reshape(1, -1)
            out.append(f"//   {name} {tuple(a.shape)}:")
            for r in rows:
                out.append("//     [" + ", ".join(f"{x:.9g}" for x in r) + "]")
        else:
            out.append(f"//   {name} {tuple(a.shape)}: (see the observer file)")
    return out


def _schur_basis(Ao):
    import scipy.linalg

    _, T = scipy.linalg.schur(Ao, output="real")
    return T


def _pi_params(observer):
    model = _observer_model(observer)
    pis = []
    for key in TRANSFERS:
        pi = model.hysteresis.get(key) if isinstance(model.hysteresis, dict) else None
        if pi is None:
            raise PiezoUIOError(f"observer: model: hysteresis.{key} missing (the PI front end is needed)")
        r = np.asarray(pi.thresholds, dtype=float).reshape(-1)
        w = np.asarray(pi.weights, dtype=float).reshape(-1)
        if r.size == 0 or r.size != w.size:
            raise PiezoUIOError(f"observer: model: hysteresis.{key}: needs as many weights as thresholds (>= 1)")
        pis.append((key, r, w))
    return pis


def _front_end(observer, front_end):
    """The front end to export: ``front_end`` (a hysteresis section) or the observer's model's."""
    if front_end is not None:
        return front_end_spec(front_end, "export_header", "front_end")
    return model_front_end(_observer_model(observer), "observer: model")


def _observer_model(observer):
    """The observer's model (a Model, parsed when the observer was loaded or designed)."""
    if observer.model is None:
        raise PiezoUIOError("observer: model missing (the PI front end is needed)")
    return observer.model


def _general_front_end_lines(spec, scalar: str, Ts: float):
    """(kNh, kPiCount, thresholds, weights, lines of the general front end) of a version 2 front end."""
    entries = [spec[k] for k in TRANSFERS]
    pi_like = [e for e in entries if e.kind not in CELL_KINDS]
    nh = max((e.thresholds.size for e in pi_like), default=0)
    counts = [e.thresholds.size if e.kind not in CELL_KINDS else 0 for e in entries]
    thr = np.zeros((4, max(nh, 1)))
    wts = np.zeros((4, max(nh, 1)))
    for t, e in enumerate(entries):
        if e.kind not in CELL_KINDS:
            r, w = e.thresholds, e.weights
            thr[t, : r.size] = r
            thr[t, r.size:] = r[-1]
            wts[t, : w.size] = w
    npc, cells, edges, mu, linear = _cell_arrays(entries, "preisach")
    nc = max((len(e.creep) for e in entries if e.creep is not None), default=0)
    poly = np.zeros((4, 3))
    rate = np.zeros((4, nc))
    cgain = np.zeros((4, nc))
    npoly, ncreep = [0] * 4, [0] * 4
    for t, e in enumerate(entries):
        if e.kind == "api":
            npoly[t] = e.poly.size
            poly[t, : npoly[t]] = e.poly
        if e.creep is not None:
            tau = e.creep.time_constants
            ncreep[t] = tau.size
            rate[t, : tau.size] = -np.expm1(-Ts / tau)  # b_m = 1 - exp(-Ts / tau_m), accurate for tau >> Ts
            cgain[t, : tau.size] = e.creep.gains
    L = [
        "",
        "//! The general front end (model file version 2, docs/hysteresis.md), per transfer yy, yz, zy, zz.",
        "#define PIEZO_UIO_PARAMS_HAS_FRONT_END 1",
        "inline constexpr int kFeKind[4] = {" + ", ".join(str(KIND_CODE[e.kind]) for e in entries)
        + "};  //!< 1 pi, 2 api, 3 preisach, 4 everett (piezo_uio::HysteresisKind)",
        f"inline constexpr int kNp = {npc};  //!< Preisach cells of the largest Preisach transfer (0: none)",
        f"inline constexpr int kNc = {nc};  //!< creep modes of the transfer with most (0: no creep)",
        "inline constexpr int kPolyCount[4] = {" + ", ".join(map(str, npoly)) + "};",
        "//! api polynomial a_2, a_3, a_4 [um/V^p] (zero past kPolyCount[t]).",
    ]
    L.extend(_array("kPoly", poly, scalar, "4 * 3", per_line=3))
    L.append("inline constexpr int kPreisachCells[4] = {" + ", ".join(map(str, cells)) + "};")
    L.append("//! Preisach edges e_0..e_N [V], one row of kNp + 1 per transfer (padding repeats the last).")
    L.extend(_array("kPreisachEdges", edges if npc > 0 else np.zeros(0), scalar, "kNp > 0 ? 4 * (kNp + 1) : 1"))
    L.append("//! Preisach weights mu_ij [um], i = 0..N-1, j = 0..i; one row of kNp (kNp + 1) / 2 per transfer.")
    L.extend(_array("kPreisachWeights", mu, scalar, "kNp > 0 ? 4 * (kNp * (kNp + 1) / 2) : 1"))
    L.append("//! Preisach linear (reversible) coefficient a_1 [um/V] per transfer (0 for the other kinds).")
    L.extend(_array("kPreisachLinear", linear, scalar, "4"))
    L.append("inline constexpr int kCreepCount[4] = {" + ", ".join(map(str, ncreep)) + "};")
    L.append("//! Creep rates b_m = 1 - exp(-Ts / tau_m) and relative gains c_m, one row of kNc per transfer.")
    L.extend(_array("kCreepRate", rate, scalar, "kNc > 0 ? 4 * kNc : 1"))
    L.extend(_array("kCreepGain", cgain, scalar, "kNc > 0 ? 4 * kNc : 1"))
    L.extend(_everett_lines(entries, scalar))
    return nh, counts, thr, wts, L


def _cell_arrays(entries, kind: str):
    """(N, cells (4,), edges (4, N + 1), weights (4, N (N + 1) / 2), linear (4,)) of the transfers of a cell
    kind (preisach, everett), N the largest grid (0: none); rows padded (edges repeat the last, never read)."""
    n_max = max((e.cells for e in entries if e.kind == kind), default=0)
    edges = np.zeros((4, n_max + 1))
    mu = np.zeros((4, n_max * (n_max + 1) // 2))
    linear = np.zeros(4)
    cells = [0] * 4
    for t, e in enumerate(entries):
        if e.kind == kind:
            n = e.cells
            cells[t] = n
            edges[t, : n + 1] = e.edges
            edges[t, n + 1:] = e.edges[-1]
            mu[t, : n * (n + 1) // 2] = e.weights
            linear[t] = e.linear
    return n_max, cells, edges, mu, linear


def _everett_lines(entries, scalar: str) -> list:
    """The everett arrays of the header (none when no transfer is of kind everett)."""
    ne, cells, edges, mu, linear = _cell_arrays(entries, "everett")
    if ne == 0:
        return []
    L = [
        "//! everett (continuous Preisach) transfers: cells, edges, weights, linear term as for preisach.",
        "#define PIEZO_UIO_PARAMS_HAS_EVERETT 1",
        f"inline constexpr int kNe = {ne};  //!< cells of the largest everett transfer",
        "inline constexpr int kEverettCells[4] = {" + ", ".join(map(str, cells)) + "};",
        "//! everett edges e_0..e_N [V], one row of kNe + 1 per transfer (padding repeats the last).",
    ]
    L.extend(_array("kEverettEdges", edges, scalar, "4 * (kNe + 1)"))
    L.append("//! everett weights mu_ij [um], i = 0..N-1, j = 0..i; one row of kNe (kNe + 1) / 2 per transfer.")
    L.extend(_array("kEverettWeights", mu, scalar, "4 * (kNe * (kNe + 1) / 2)"))
    L.append("//! everett linear (reversible) coefficient a_1 [um/V] per transfer (0 for the other kinds).")
    L.extend(_array("kEverettLinear", linear, scalar, "4"))
    return L


def _check_matrix(name, a, shape):
    a = np.asarray(a, dtype=float)
    if a.shape != tuple(shape):
        raise PiezoUIOError(f"observer: {name} has shape {a.shape}, expected {tuple(shape)}")
    if not np.all(np.isfinite(a)):
        raise PiezoUIOError(f"observer: {name} contains non-finite numbers")
    return a


def _initial_state_constants(observer, spec) -> tuple[int, list[float]]:
    """The settling samples and the searched voltage range of a start at rest
    (:mod:`piezo_uio.runtime.initial_state`): the model's calibrated range, else the operators'."""
    from piezo_uio.runtime.initial_state import search_range, settle_samples

    model = getattr(observer, "model", None)
    vr = getattr(model, "voltage_range", None)
    (ly, hy), (lz, hz) = search_range(spec, vr)
    return settle_samples(observer), [ly, hy, lz, hz]


def render_header(observer, scalar: str = "float", basis: str = "design", source: str = "",
                  front_end=None) -> str:
    """The text of the parameter header for ``observer`` (see the module docstring). ``front_end``: a
    ``hysteresis`` section (docs/hysteresis.md, DC-normalised) to export instead of the model's."""
    from piezo_uio.observer.file import METHODS, Observer

    if not isinstance(observer, Observer):
        raise PiezoUIOError("export_header: expected a piezo_uio.observer.file.Observer (or an observer file path)")
    if observer.method not in METHODS:  # (it becomes a string literal of the header)
        raise PiezoUIOError(f"observer: method must be one of {METHODS}")
    if scalar not in SCALARS:
        raise PiezoUIOError(f"export_header: scalar must be one of {SCALARS}, got {scalar!r}")
    if basis not in BASES:
        raise PiezoUIOError(f"export_header: basis must be one of {BASES}, got {basis!r}")
    Ao = np.asarray(observer.Ao, dtype=float)
    if Ao.ndim != 2 or Ao.shape[0] != Ao.shape[1]:
        raise PiezoUIOError(f"observer: Ao must be square, got shape {Ao.shape}")
    nw = Ao.shape[0]
    nx = int(observer.nx)
    if nw < 1:
        raise PiezoUIOError("observer: Ao is empty (nw = 0): nothing to export")
    nout = 4 + nx
    Ao = _check_matrix("Ao", Ao, (nw, nw))
    Bo = _check_matrix("Bo", observer.Bo, (nw, RUNTIME_INPUTS))
    Co = _check_matrix("Co", observer.Co, (nout, nw))
    Do = _check_matrix("Do", observer.Do, (nout, RUNTIME_INPUTS))
    Cp = _check_matrix("Cp", observer.Cp, (2, nw))
    Dp = _check_matrix("Dp", observer.Dp, (2, 4))
    Ts = float(observer.Ts)
    if not (math.isfinite(Ts) and Ts > 0):
        raise PiezoUIOError(f"observer: sample time must be positive and finite, got {Ts!r}")
    if basis == "schur":
        T = _schur_basis(Ao)
        Ao, Bo, Co, Cp = T.T @ Ao @ T, T.T @ Bo, Co @ T, Cp @ T
    spec = _front_end(observer, front_end)
    _check_configures(spec, scalar, Ts, source or "observer")
    fe_lines: list[str] = []
    if is_classical_pi(spec) and front_end is None:
        pis = _pi_params(observer)
        nh = max(r.size for _, r, _ in pis)
        counts = [r.size for _, r, _ in pis]
        thr = np.zeros((4, nh))
        wts = np.zeros((4, nh))
        for t, (_, r, w) in enumerate(pis):
            thr[t, : r.size] = r
            thr[t, r.size:] = r[-1]
            wts[t, : w.size] = w
    else:
        nh, counts, thr, wts, fe_lines = _general_front_end_lines(spec, scalar, Ts)
    rho = float(np.max(np.abs(np.linalg.eigvals(Ao))))

    L = []
    L.append("// Generated by piezo_uio.export.header (piezo-uio export-header): one designed observer's parameters.")
    L.append("// Do not edit; export again from the observer file instead.")
    if source:
        base = os.path.basename(source)
        L.append(f"// Source: {base}" if _FILE_NAME.fullmatch(base) else
                 "// Source: (an observer file whose name has other characters than letters, digits, _ . + -)")
    L.append(f"// Method: {observer.method}; scalar: {scalar}; basis: {basis}; "
             f"spectral radius of Ao: {rho:.9g}")
    L.append("// Runtime (docs/ARCHITECTURE.md): u = [y, z, g_yy, g_yz, g_zy, g_zz] (um);")
    L.append("//   out[k] = Co w[k] + Do u[k] = [Fy, Fz (mN), y, z (um), x_hat (nx)];  w[k+1] = Ao w[k] + Bo u[k];")
    L.append("//   a non-finite delta[k] is replaced by Cp w[k] + Dp g[k]. Arrays are row-major.")
    L.append("// Named gains of the design (informative; the runtime uses only the arrays below):")
    L.extend(_gain_comments(observer.gains))
    L.append("#pragma once")
    L.append("")
    L.append(f"#define PIEZO_UIO_PARAMS_SCALAR_IS_DOUBLE {1 if scalar == 'double' else 0}")
    L.append("#define PIEZO_UIO_PARAMS_HAS_SPARSE 1  // kSp* below: the CSR of the stacked step matrix")
    L.append("#define PIEZO_UIO_PARAMS_HAS_INITIAL_STATE 1  // kSettleSamples, kVoltageRange: the start at rest")
    L.append("")
    L.append(f"namespace {NAMESPACE} {{")
    L.append("")
    L.append(f"using Scalar = {scalar};")
    L.append(f'inline constexpr const char kMethod[] = "{observer.method}";')
    L.append(f'inline constexpr const char kBasis[] = "{basis}";')
    L.append(f"inline constexpr double kTs = {repr(Ts)};  //!< sample time [s]")
    L.append(f"inline constexpr int kNw = {nw};  //!< observer internal states")
    L.append(f"inline constexpr int kNx = {nx};  //!< model states (x_hat rows of Co, Do)")
    L.append(f"inline constexpr int kNu = {RUNTIME_INPUTS};  //!< runtime inputs [y, z, g_yy, g_yz, g_zy, g_zz]")
    L.append(f"inline constexpr int kNout = {nout};  //!< outputs [Fy, Fz, y, z, x_hat]")
    L.append(f"inline constexpr int kNh = {nh};  //!< hysterons of the largest PI")
    settle, vrange = _initial_state_constants(observer, spec)
    L.append("//! The start at rest (piezo_uio_start_at_rest): samples that settle the observer at rest, and the")
    L.append("//! voltages [V] (Uy lo, hi, Uz lo, hi) within which the earlier excursion is searched.")
    L.append(f"inline constexpr int kSettleSamples = {settle};")
    L.append("inline constexpr double kVoltageRange[4] = {" + ", ".join(repr(float(x)) for x in vrange) + "};")
    L.append("")
    L.extend(_array("kAo", Ao, scalar, "kNw * kNw"))
    L.extend(_array("kBo", Bo, scalar, "kNw * kNu"))
    L.extend(_array("kCo", Co, scalar, "kNout * kNw"))
    L.extend(_array("kDo", Do, scalar, "kNout * kNu"))
    L.extend(_array("kCp", Cp, scalar, "2 * kNw"))
    L.extend(_array("kDp", Dp, scalar, "2 * 4"))
    L.append("")
    row_start, cols, vals = _stacked_csr(Ao, Bo, Co, Do, scalar)
    rows_s, cols_s = nw + 4, nw + 6
    L.append(f"//! Sparsity of the stacked step matrix S = [Ao Bo; Co(0:4) Do(0:4)] ({rows_s} x {cols_s}), by rows"
             f" (CSR): {len(cols)} of {rows_s * cols_s} entries are nonzero.")
    L.append("inline constexpr int kSpRows = kNw + 4;")
    L.append("inline constexpr int kSpCols = kNw + 6;")
    L.append(f"inline constexpr int kSpNnz = {len(cols)};")
    L.extend(_int_array("kSpRowStart", row_start, "kSpRows + 1"))
    L.extend(_int_array("kSpColIndex", cols, "kSpNnz > 0 ? kSpNnz : 1"))
    L.extend(_array("kSpValue", vals, scalar, "kSpNnz > 0 ? kSpNnz : 1"))
    L.append("")
    L.append("//! Hysterons in use per transfer (yy, yz, zy, zz); later entries of the rows below are padding.")
    L.append("inline constexpr int kPiCount[4] = {" + ", ".join(str(c) for c in counts) + "};")
    L.append("//! PI thresholds r_i [V] and weights w_i [um/V], one row per transfer (Eq. 7).")
    dims = "4 * kNh" if not fe_lines else "kNh > 0 ? 4 * kNh : 1"
    if nh == 0:  # (a v2 front end without pi / api transfers: one padding entry)
        thr = wts = np.zeros(0)
    L.extend(_array("kPiThresholds", thr, scalar, dims, per_line=5))
    L.extend(_array("kPiWeights", wts, scalar, dims, per_line=5))
    L.extend(fe_lines)
    L.append("")
    L.append(f"}}  // namespace {NAMESPACE}")
    L.append("")
    return "\n".join(L)


def export_header(observer, path, scalar: str = "float", basis: str = "design", front_end=None,
                  where: str = "") -> str:
    """Write the constexpr parameter header of ``observer`` (an Observer or an observer file path)
    to ``path`` atomically (temporary file in the same directory, then rename). Returns the path.
    ``where``: the file an Observer was read from, named in errors (a path given as ``observer`` is
    named in the header's comment and in errors).

    Raises PiezoUIOError (or ModelError / DesignError for a bad observer file) with a one-line
    message naming what is wrong.
    """
    source = ""
    if isinstance(observer, (str, os.PathLike)):
        from piezo_uio.observer.file import load_observer

        source = os.fspath(observer)
        observer = load_observer(source)
    where = source or where
    try:
        text = render_header(observer, scalar=scalar, basis=basis, source=source, front_end=front_end)
    except PiezoUIOError as exc:  # (the observer's file named, as every error of an input is)
        msg = str(exc)
        if not where or where in msg:
            raise
        if msg.startswith("observer: "):  # (_check_configures names "observer" when it has no file)
            msg = msg[len("observer: "):]
        raise PiezoUIOError(f"{where}: {msg}") from None
    if len(text) > HEADER_MAX_BYTES:  # (no firmware build takes it; checked before anything is written)
        raise PiezoUIOError(f"{where or 'observer'}: the header would be {len(text) / (1 << 20):.1f} MiB, over the "
                            f"{HEADER_MAX_BYTES >> 20} MiB a parameter header may have (smaller grids or fewer "
                            "hysterons)")
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise PiezoUIOError(f"{path}: output directory {directory!r} does not exist")
    with AtomicWriter(path, "w") as fh:
        fh.write(text)
    return path
