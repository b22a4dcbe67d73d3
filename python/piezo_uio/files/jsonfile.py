"""The tool's JSON files (model, observer and summary files).

Reading (:func:`load_json`): no content can make a traceback: a size cap, integers of bounded length,
nesting depth of at most :data:`MAX_DEPTH`, no key twice in one object (JSON parsers disagree on which
one wins: the file is ambiguous); every problem is one line naming the file (and the line and column
where the JSON parser gives one).

Writing (:func:`json_ready`, :func:`save_json`): one rule for every file the tool writes: arrays become
nested lists, complex numbers ``[re, im]``, numpy scalars Python numbers, and every non-finite number
(NaN, +-inf) ``null``, so that the text is strict JSON (no ``NaN`` / ``Infinity`` literals)."""

from __future__ import annotations

import json
import math
import os
from typing import Any

import numpy as np

from piezo_uio.errors import ModelError, PiezoUIOError
from piezo_uio.files.atomic import AtomicWriter
from piezo_uio.limits import JSON_MAX_BYTES

__all__ = ["load_json", "json_ready", "save_json", "MAX_INT_DIGITS", "MAX_DEPTH"]

#: An integer literal with more digits than this is refused (no parameter needs more than 20).
MAX_INT_DIGITS = 100
#: Arrays and objects nested deeper than this are refused (the deepest file the tool writes: 6).
MAX_DEPTH = 64


class _Duplicate(ValueError):
    pass


def _unique_keys(pairs: list) -> dict:
    out: dict = {}
    for k, v in pairs:
        if k in out:
            raise _Duplicate(k)
        out[k] = v
    return out


def _depth_exceeds(obj: Any, limit: int) -> bool:
    """True when ``obj`` (parsed JSON) nests lists and dicts deeper than ``limit`` (iterative: no
    recursion, whatever the depth)."""
    stack = [(obj, 1)]
    while stack:
        o, depth = stack.pop()
        if isinstance(o, dict):
            o = o.values()
        elif not isinstance(o, list):
            continue
        if depth > limit:
            return True
        stack.extend((v, depth + 1) for v in o if isinstance(v, (list, dict)))
    return False


class _TooLong(ValueError):
    pass


def _parse_int(text: str) -> int:
    digits = len(text.lstrip("-"))
    if digits > MAX_INT_DIGITS:
        raise _TooLong(f"an integer of {digits} digits (more than {MAX_INT_DIGITS})")
    return int(text)


def _parse_constant(name: str) -> float:
    return float(name)  # NaN, Infinity, -Infinity: kept (the validation of each key refuses them)


def load_json(path: str | os.PathLike[str], error: type[Exception] = ModelError, what: str = "file") -> Any:
    """The parsed content of the JSON file ``path``; ``error`` (a PiezoUIOError class) with a one-line
    message naming the file for anything unreadable: missing, not UTF-8, larger than
    :data:`~piezo_uio.limits.JSON_MAX_BYTES`, invalid JSON, huge integers, too deep nesting."""
    src = os.fspath(path)
    try:
        with open(src, "rb") as f:
            data = f.read(JSON_MAX_BYTES + 1)
    except OSError as exc:
        raise error(f"{src}: cannot read {what}: {exc.strerror or exc}") from None
    if len(data) > JSON_MAX_BYTES:
        raise error(f"{src}: larger than {JSON_MAX_BYTES >> 20} MiB: not a {what}")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{src}: not UTF-8 text (byte {exc.start})") from None
    if text.startswith("\ufeff"):
        text = text[1:]
    try:
        data = json.loads(text, parse_int=_parse_int, parse_constant=_parse_constant,
                          object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise error(f"{src}: line {exc.lineno} column {exc.colno}: invalid JSON: {exc.msg}") from None
    except _TooLong as exc:
        raise error(f"{src}: invalid {what}: {exc}") from None
    except _Duplicate as exc:
        raise error(f"{src}: invalid {what}: the key {str(exc)[:80]!r} appears twice in one object "
                    "(which one counts would be a guess)") from None
    except RecursionError:
        raise error(f"{src}: invalid {what}: JSON nested too deeply") from None
    except (ValueError, OverflowError) as exc:
        raise error(f"{src}: invalid JSON: {str(exc)[:120]}") from None
    if _depth_exceeds(data, MAX_DEPTH):
        raise error(f"{src}: invalid {what}: JSON nested deeper than {MAX_DEPTH} levels")
    return data


def json_ready(obj: Any) -> Any:
    """A copy of ``obj`` that :func:`json.dumps` writes as strict JSON (recursively): dict keys as
    strings, tuples and arrays as lists, complex numbers as ``[re, im]`` (an array's last axis), numpy
    scalars as Python numbers, and every non-finite float (NaN, +-inf) as None (``null``)."""
    if isinstance(obj, dict):
        return {str(k): json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if isinstance(obj, np.ndarray):
        if np.iscomplexobj(obj):
            return json_ready(np.stack([obj.real, obj.imag], axis=-1))
        return json_ready(obj.tolist())
    if isinstance(obj, (complex, np.complexfloating)):
        return [json_ready(float(obj.real)), json_ready(float(obj.imag))]
    if isinstance(obj, np.generic):
        return json_ready(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def save_json(path: str | os.PathLike[str], data: Any, indent: int, error: type[Exception] = PiezoUIOError,
              verb: str = "write", fsync: bool = False) -> None:
    """Write ``json_ready(data)`` to ``path`` atomically (:class:`~piezo_uio.files.atomic.AtomicWriter`),
    with a final newline."""
    text = json.dumps(json_ready(data), indent=indent, allow_nan=False)
    with AtomicWriter(path, "w", error=error, verb=verb, fsync=fsync) as fh:
        fh.write(text)
        fh.write("\n")
