"""Reading the tool's JSON files (model and observer files) so that no content can make a traceback:
a size cap, integers of bounded length, nesting depth within what the parser handles; every problem is
one line naming the file (and the line and column where the JSON parser gives one)."""

from __future__ import annotations

import json
import os
from typing import Any

from piezo_uio.errors import ModelError
from piezo_uio.limits import JSON_MAX_BYTES

__all__ = ["load_json", "MAX_INT_DIGITS"]

#: An integer literal with more digits than this is refused (no parameter needs more than 20).
MAX_INT_DIGITS = 100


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
        return json.loads(text, parse_int=_parse_int, parse_constant=_parse_constant)
    except json.JSONDecodeError as exc:
        raise error(f"{src}: line {exc.lineno} column {exc.colno}: invalid JSON: {exc.msg}") from None
    except _TooLong as exc:
        raise error(f"{src}: invalid {what}: {exc}") from None
    except RecursionError:
        raise error(f"{src}: invalid {what}: JSON nested too deeply") from None
    except (ValueError, OverflowError) as exc:
        raise error(f"{src}: invalid JSON: {str(exc)[:120]}") from None
