"""Reading the fields of a file section: every error is a :class:`~piezo_uio.errors.ModelError` whose
message names the source and the key path (``model.json: hysteresis.yy.weights[3]: ...``)."""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from piezo_uio.errors import ModelError
from piezo_uio.model.conventions import TRANSFERS

__all__ = ["frozen_array", "field_error", "join_path", "as_object", "get_key", "number", "vector", "finite",
           "only_transfer_keys"]


def frozen_array(a) -> np.ndarray:
    """A float64 copy of ``a``, read-only."""
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def field_error(src: str, path: str, msg: str) -> ModelError:
    return ModelError(f"{src}: {path}: {msg}" if path else f"{src}: {msg}")


def join_path(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def as_object(x, src: str, path: str) -> Mapping:
    if not isinstance(x, Mapping):
        raise field_error(src, path or "top level", f"expected a JSON object, got {type(x).__name__}")
    return x


def get_key(d, key: str, src: str, path: str):
    d = as_object(d, src, path)
    if key not in d:
        raise field_error(src, join_path(path, key), "missing key")
    return d[key]


def number(x, src: str, path: str) -> float:
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.integer, np.floating)):
        raise field_error(src, path, f"expected a number, got {x!r}")
    try:
        v = float(x)
    except OverflowError:
        raise field_error(src, path, "an integer beyond the float range") from None
    if not math.isfinite(v):
        raise field_error(src, path, f"non-finite number ({v!r})")
    return v


def vector(x, src: str, path: str) -> np.ndarray:
    if isinstance(x, np.ndarray):
        if x.ndim != 1:
            raise field_error(src, path, f"wrong shape: expected a list of numbers, got shape {x.shape}")
        x = x.tolist()
    if not isinstance(x, (list, tuple)):
        raise field_error(src, path, f"wrong shape: expected a list of numbers, got {type(x).__name__}")
    if set(map(type, x)) <= {int, float}:  # (the common case, without a Python float per element)
        try:
            a = np.array(x, dtype=np.float64)
        except OverflowError:  # an integer beyond float range: the loop below names it
            pass
        else:
            finite(a, src, path)
            return a
    out = []
    for i, e in enumerate(x):
        if isinstance(e, (list, tuple, dict, np.ndarray)):
            raise field_error(src, f"{path}[{i}]", "wrong shape: expected a number, got a nested value")
        out.append(number(e, src, f"{path}[{i}]"))
    return np.array(out, dtype=np.float64)


def finite(a: np.ndarray, src: str, path: str) -> None:
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise field_error(src, f"{path}[{bad[0]}]", f"non-finite number ({float(a[bad[0]])!r})")


def only_transfer_keys(d: Mapping, src: str, path: str) -> None:
    """Refuse a key of a per-transfer section that is not one of TRANSFERS."""
    for k in d:
        if k not in TRANSFERS:
            raise field_error(src, join_path(path, str(k)), f"unexpected key (expected {', '.join(TRANSFERS)})")
