"""The signals of .mat files that are not one vector per column: ControlDesk recordings, Simulink
"Structure With Time" variables and a single N x 5 / N x 7 matrix (for the MAT v5 reader).

* ControlDesk: a struct with ``X`` (the time base(s): ``Data``, ``Unit``) and ``Y`` (a struct array:
  ``Name`` a path like ``"Model Root"/"Plant IO"/"Uy"``, ``Data``, ``Unit``, ``XIndex`` the time base);
  each ``Y(k)`` is a signal, also named ``VAR.Y(k)``.
* Simulink To Workspace / logging "Structure With Time": ``time`` and ``signals(k).values`` with
  ``label`` (else ``blockName``); a signal with m > 1 columns gives ``LABEL:1`` .. ``LABEL:m``; also
  named ``VAR.signals(k)`` (``VAR.signals(k):j``).

(A numeric matrix with 5 or 7 columns is read by :func:`piezo_uio.logs.signals.matrix_signals`.)

The mapping is the same for both containers: for MAT v5 the variables are loaded with
``scipy.io.loadmat`` (whole, within the MAT v5 size bound) once the strict parser of
:mod:`~piezo_uio.logs.mat5` has checked the file's element structure; for v7.3
(:mod:`~piezo_uio.logs.mat73`) the structs are walked through their HDF5 object references and the long
numeric arrays stay in the file as *lazy arrays* (``shape`` and ``dtype`` in MATLAB's order, ``vector()``
and ``column(j)``: sliceable 1-D views read block by block).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.logs.signals import Signal

__all__ = ["struct_signals", "STRUCT_FIELDS"]

#: the struct fields the mapping reads (a v7.3 reader need not look at the others: Capture, Description)
STRUCT_FIELDS = frozenset({"X", "Y", "Name", "Data", "Unit", "XIndex", "time", "signals", "values", "label",
                           "blockName"})


def _text(v: Any) -> str:
    if isinstance(v, str):
        return v
    arr = np.asarray(v)
    if arr.size == 0:
        return ""
    if arr.dtype.kind in "US":
        return "".join(str(x) for x in arr.reshape(-1))
    return str(arr.reshape(-1)[0])


def _lazy(v: Any) -> bool:
    """Whether ``v`` is a lazy array of a v7.3 file (read block by block) rather than a loaded value."""
    return hasattr(v, "column") and hasattr(v, "vector")


def _numeric(v: Any, where: str) -> Any:
    arr = v if _lazy(v) else np.asarray(v)
    if arr.dtype.kind not in "biuf":
        raise LogError(f"{where}: not a real numeric array (type {arr.dtype})")
    return arr


def _vector(v: Any, where: str) -> Any:
    arr = _numeric(v, where)
    if len(arr.shape) > 1 and sum(1 for s in arr.shape if s != 1) > 1:
        raise LogError(f"{where}: not a vector (shape {tuple(arr.shape)})")
    if _lazy(arr):
        return arr.vector()
    return arr.reshape(-1).astype(np.float64, copy=False)


def _columns(v: Any, n: int, where: str) -> list[Any]:
    """The columns of ``v`` (an n x m matrix, or a vector of n samples) as 1-D vectors."""
    arr = _numeric(v, where)
    shape = tuple(arr.shape)
    if len(shape) <= 1 or (len(shape) == 2 and 1 in shape and shape[0] != n):
        vec = _vector(arr, where)
        if vec.shape[0] == n:
            return [vec]
    elif len(shape) == 2 and shape[0] == n:
        if _lazy(arr):
            return [arr.column(j) for j in range(shape[1])]
        return [arr[:, j].astype(np.float64) for j in range(shape[1])]
    raise LogError(f"{where} has shape {shape}, not (time samples {n}, columns)")


def _items(v: Any) -> list[Any]:
    return v if isinstance(v, list) else [v] if isinstance(v, dict) else list(np.asarray(v, dtype=object).reshape(-1))


def _controldesk(var: str, rec: dict, path: str) -> tuple[list[Signal], dict[str, Signal]]:
    xs = _items(rec["X"])
    times = {}
    for j, x in enumerate(xs, start=1):
        if not isinstance(x, dict) or "Data" not in x:
            raise LogError(f"{path}: {var}.X({j}) has no Data field")
        base = f"{var}.X({j})"
        unit = _text(x.get("Unit", "")) or None
        times[base] = Signal(base, _vector(x["Data"], f"{path}: {base}.Data"), unit, base)
    signals = []
    for k, y in enumerate(_items(rec["Y"]), start=1):
        if not isinstance(y, dict) or "Data" not in y:
            raise LogError(f"{path}: {var}.Y({k}) has no Data field")
        field = f"{var}.Y({k})"
        name = _text(y.get("Name", "")) or field
        xi = int(np.asarray(y.get("XIndex", 1)).reshape(-1)[0]) if np.size(y.get("XIndex", 1)) else 1
        base = f"{var}.X({xi})"
        if base not in times:
            raise LogError(f"{path}: {field} ({name}) refers to time base X({xi}), which the file does not have")
        signals.append(Signal(name, _vector(y["Data"], f"{path}: {field}.Data ({name})"),
                              _text(y.get("Unit", "")) or None, base, aliases=(field, field + ".Data")))
    return signals, times


def _simulink(var: str, rec: dict, path: str) -> tuple[list[Signal], dict[str, Signal]]:
    base = f"{var}.time"
    t = _vector(rec["time"], f"{path}: {base}")
    times = {base: Signal(base, t, None, base)}
    signals = []
    for k, sig in enumerate(_items(rec["signals"]), start=1):
        if not isinstance(sig, dict) or "values" not in sig:
            raise LogError(f"{path}: {var}.signals({k}) has no values field")
        field = f"{var}.signals({k})"
        name = _text(sig.get("label", "")) or _text(sig.get("blockName", "")) or field
        columns = _columns(sig["values"], t.shape[0], f"{path}: {field}.values ({name})")
        m = len(columns)
        for j, col in enumerate(columns):
            suffix = f":{j + 1}" if m > 1 else ""
            signals.append(Signal(name + suffix, col, None, base, aliases=(field + suffix, f"{field}.values{suffix}")))
    return signals, times


def struct_signals(data: dict, path: str) -> tuple[list[Signal], dict[str, Signal]]:
    """The signals and time bases of the ControlDesk and Simulink structs among ``data`` (variable name ->
    value: loadmat's ``simplify_cells`` output, or the same shapes from a v7.3 file with lazy arrays)."""
    signals: list[Signal] = []
    times: dict[str, Signal] = {}
    for var, rec in data.items():
        if var.startswith("__") or not isinstance(rec, dict):
            continue
        if "X" in rec and "Y" in rec:
            s, tb = _controldesk(var, rec, path)
        elif "time" in rec and "signals" in rec:
            s, tb = _simulink(var, rec, path)
        else:
            continue
        signals += s
        times.update(tb)
    return signals, times
