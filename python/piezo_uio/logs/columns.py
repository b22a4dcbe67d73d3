"""The column map: which column of a log file holds which canonical column (:mod:`piezo_uio.logs.schema`).

A mapping is given as ``"y=disp_y,Uy=V1"`` or a dict (canonical name -> name in the file); a column not
mapped is looked for under its canonical name. A name matches a column of that name, else one whose
last path component (:func:`leaf`) is the same: ``Uy`` finds ``"Model Root"/"Plant IO"/"Uy"`` or ``uy``;
two such columns are refused, listing them. One file column may take one role only.
"""

from __future__ import annotations

from typing import Mapping, Sequence

from piezo_uio.errors import LogError
from piezo_uio.logs.schema import ALL_COLUMNS, REQUIRED

__all__ = ["parse_column_map", "resolve_columns", "leaf"]


def leaf(name: str) -> str:
    """The last path component of a column or signal name, quotes and spaces stripped, case folded:
    ``'"Model Root"/"Plant IO"/"Uy"'`` -> ``"uy"``. Names that are equal here match (when no name matches
    exactly)."""
    part = name.replace("\\", "/").rstrip("/").split("/")[-1]
    return part.strip().strip("\"'").strip().casefold()


def parse_column_map(text: str | Mapping[str, str] | None) -> dict[str, str]:
    """Parse ``"y=disp_y,Uy=V1"`` into ``{"y": "disp_y", "Uy": "V1"}`` (canonical name -> name in the file).

    A dict is validated the same way. Raises LogError on an unknown canonical name, a canonical name or a
    file column given twice, or an empty part, quoting the offending text.
    """
    if text is None:
        return {}
    if isinstance(text, Mapping):
        items = [(str(k), str(v), f"{k}={v}") for k, v in text.items()]
    else:
        if not isinstance(text, str):
            raise LogError(f"column mapping: expected a string like 'y=disp_y,Uy=V1', got {text!r}")
        if not text.strip():
            return {}
        items = []
        for part in text.split(","):
            if part.count("=") != 1:
                raise LogError(f"column mapping {text!r}: {part!r} is not of the form NAME=COLUMN")
            key, value = part.split("=")
            items.append((key.strip(), value.strip(), part))
    result: dict[str, str] = {}
    for key, value, part in items:
        if not key or not value:
            raise LogError(f"column mapping: empty name in {part!r}")
        if key not in ALL_COLUMNS:
            raise LogError(
                f"column mapping: unknown column {key!r} in {part!r} (known: {', '.join(ALL_COLUMNS)})"
            )
        if key in result:
            raise LogError(f"column mapping: {key!r} is given twice ({part!r})")
        if value in result.values():
            raise LogError(f"column mapping: file column {value!r} is mapped twice ({part!r})")
        result[key] = value
    return result


def resolve_columns(found: Sequence[str], mapping: Mapping[str, str], where: str,
                    required: Sequence[str] = REQUIRED) -> dict[str, int]:
    """Canonical name -> index into ``found``; LogError naming what is missing and what was found."""
    index: dict[str, list[int]] = {}
    by_leaf: dict[str, list[int]] = {}
    for i, name in enumerate(found):
        index.setdefault(name, []).append(i)
        by_leaf.setdefault(leaf(name), []).append(i)
    result: dict[str, int] = {}
    missing = []
    for canon in ALL_COLUMNS:
        name = mapping.get(canon, canon)
        hits = index.get(name, [])
        if not hits:  # a path ("Model Root/Plant IO/Uy"), another case, quotes: by the last component
            hits = by_leaf.get(leaf(name), [])
            if len(hits) > 1:
                shown = ", ".join(repr(found[i]) for i in hits[:10])
                raise LogError(f"{where}: {name!r} (for {canon}) matches {len(hits)} columns: {shown}; choose "
                               f"one with --columns {canon}=FULL_NAME")
        if len(hits) > 1:
            raise LogError(f"{where}: column {name!r} appears {len(hits)} times")
        if hits:
            result[canon] = hits[0]
        elif canon in required or canon in mapping:
            missing.append(name if name == canon else f"{name} (for {canon})")
    if missing:
        shown = ", ".join(repr(c) for c in found[:30]) + (", ..." if len(found) > 30 else "")
        raise LogError(f"{where}: missing column(s) {', '.join(missing)}; columns found: {shown or 'none'}")
    roles: dict[int, str] = {}
    for canon, i in result.items():  # one file column, one role (--columns y=z would read z as y and as z)
        if i in roles:
            raise LogError(f"{where}: column {found[i]!r} would be read as both {roles[i]} and {canon}; map "
                           f"{canon if canon in mapping else roles[i]} to another column")
        roles[i] = canon
    return result

