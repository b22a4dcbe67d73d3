"""The tool's JSON files (model, observer and summary files).

Reading (:func:`load_json`): no content can make a traceback: a size cap, at most
:data:`~piezo_uio.limits.JSON_MAX_CONTAINERS` arrays and objects and
:data:`~piezo_uio.limits.JSON_MAX_STRINGS` strings (counted from the raw bytes before parsing: what a
parsed file costs in memory is bounded by its size), integers of bounded length,
nesting depth of at most :data:`MAX_DEPTH`, no key twice in one object (JSON parsers disagree on which
one wins: the file is ambiguous); every problem is one line naming the file (and the line and column
where the JSON parser gives one).

Writing (:func:`json_ready`, :func:`save_json`): one rule for every file the tool writes: arrays become
nested lists, complex numbers ``[re, im]``, numpy scalars Python numbers, and every non-finite number
(NaN, +-inf) ``null``, so that the text is strict JSON (no ``NaN`` / ``Infinity`` literals)."""

from __future__ import annotations

import copy
import json
import math
import os
import re
from typing import Any

import numpy as np

from piezo_uio.errors import ModelError, PiezoUIOError
from piezo_uio.files.atomic import AtomicWriter
from piezo_uio.limits import JSON_MAX_BYTES, JSON_MAX_CONTAINERS, JSON_MAX_STRINGS

__all__ = ["load_json", "json_ready", "copy_json", "save_json", "readable_text", "MAX_INT_DIGITS", "MAX_DEPTH"]

#: An integer literal with more digits than this is refused (no parameter needs more than 20).
MAX_INT_DIGITS = 100
#: Arrays and objects nested deeper than this are refused (the deepest file the tool writes: 6).
MAX_DEPTH = 64
#: Model and observer files whose text is longer than this are written without indentation.
INDENT_MAX_BYTES = 1 << 20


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
        if not set(map(type, o)) & {list, dict}:  # (a long list of numbers, at C speed)
            continue
        stack.extend((v, depth + 1) for v in o if isinstance(v, (list, dict)))
    return False


class _TooLong(ValueError):
    pass


def _parse_int(text: str) -> int:
    digits = len(text.lstrip("-"))
    if digits > MAX_INT_DIGITS:
        raise _TooLong(f"an integer of {digits} digits (more than {MAX_INT_DIGITS})")
    return int(text)


_LONG_DIGITS = re.compile(rb"[0-9]{%d}" % (MAX_INT_DIGITS + 1))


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
    # upper bounds (a bracket or quote inside a string counts too): each parsed container or string
    # costs ~60 bytes whatever its text, so these keep the parse within a few hundred MB
    containers = data.count(b"[") + data.count(b"{")
    if containers > JSON_MAX_CONTAINERS:
        raise error(f"{src}: invalid {what}: more than {JSON_MAX_CONTAINERS} arrays and objects")
    if data.count(b'"') > 2 * JSON_MAX_STRINGS:
        raise error(f"{src}: invalid {what}: more than {JSON_MAX_STRINGS} strings")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{src}: not UTF-8 text (byte {exc.start})") from None
    if text.startswith("\ufeff"):
        text = text[1:]
    # integers are checked one by one only when the text has a run of digits long enough for one
    # beyond MAX_INT_DIGITS (the check per integer is Python code: seconds on a file of millions)
    long_run = _LONG_DIGITS.search(data) is not None
    try:
        data = json.loads(text, parse_int=_parse_int if long_run else None, parse_constant=_parse_constant,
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


_ATOMS = frozenset((int, str, bool, type(None)))


def _flat(seq) -> list | None:
    """A list of a sequence of plain numbers, strings, booleans and nulls, every float finite, at C speed
    (a weight grid, a long metadata list); None for anything else (the element-wise path)."""
    types = set(map(type, seq))
    if types <= _ATOMS:
        return list(seq)
    if types <= _ATOMS | {float}:
        if all(map(math.isfinite, (v for v in seq if type(v) is float))):
            return list(seq)
    return None


def copy_json(obj: Any) -> Any:
    """A deep copy of parsed JSON data (dicts, lists, plain values; anything else by ``copy.deepcopy``),
    lists of plain values copied at C speed."""
    if isinstance(obj, dict):
        return {k: copy_json(v) for k, v in obj.items()}
    if isinstance(obj, list):
        if set(map(type, obj)) <= _ATOMS | {float}:
            return list(obj)
        return [copy_json(v) for v in obj]
    if type(obj) in _ATOMS or type(obj) is float:
        return obj
    return copy.deepcopy(obj)


def json_ready(obj: Any) -> Any:
    """A copy of ``obj`` that :func:`json.dumps` writes as strict JSON (recursively): dict keys as
    strings, tuples and arrays as lists, complex numbers as ``[re, im]`` (an array's last axis), numpy
    scalars as Python numbers, and every non-finite float (NaN, +-inf) as None (``null``)."""
    if isinstance(obj, dict):
        return {str(k): json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        flat = _flat(obj)
        if flat is not None:
            return flat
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


def readable_text(data: Any, indent: int | None, src: str, error: type[Exception] = PiezoUIOError,
                  verb: str = "save") -> str:
    """``data`` (JSON-ready) as JSON text that :func:`load_json` reads back: indented when it is small
    (under :data:`INDENT_MAX_BYTES` without indentation: a file to read), else without indentation (the
    indenting encoder is Python code, many times slower and larger); ``error`` naming ``src`` when it is
    larger than :data:`~piezo_uio.limits.JSON_MAX_BYTES` (nothing is written)."""
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    if len(text) < INDENT_MAX_BYTES and indent is not None:
        text = json.dumps(data, indent=indent, allow_nan=False)
    if len(text) >= JSON_MAX_BYTES:
        raise error(f"{src}: cannot {verb}: the file would be {len(text) / (1 << 20):.1f} MiB, over the "
                    f"{JSON_MAX_BYTES >> 20} MiB that model and observer files may have")
    return text


def save_json(path: str | os.PathLike[str], data: Any, indent: int, error: type[Exception] = PiezoUIOError,
              verb: str = "write", fsync: bool = False, readable: bool = False) -> None:
    """Write ``json_ready(data)`` to ``path`` atomically (:class:`~piezo_uio.files.atomic.AtomicWriter`),
    with a final newline; ``readable``: a file :func:`load_json` reads back (see :func:`readable_text`)."""
    data = json_ready(data)
    if readable:
        text = readable_text(data, indent, os.fspath(path), error, verb)
    else:
        text = json.dumps(data, indent=indent, allow_nan=False)
    with AtomicWriter(path, "w", error=error, verb=verb, fsync=fsync) as fh:
        fh.write(text)
        fh.write("\n")
