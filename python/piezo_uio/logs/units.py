"""Units of a log's columns: read from the file where it carries them, converted to s, V, um, mN.

A unit comes from a unit row under a CSV header, a ``name [unit]`` / ``name (unit)`` header, or a
unit field of the format (MDF, TDMS, ControlDesk, an HDF5 ``unit`` / ``units`` attribute, Parquet
field metadata). Known units (case as written; ``u``, ``µ`` and ``μ`` all mean micro):

    t          s, ms, us
    Uy, Uz     V, mV
    y, z       m, mm, um, nm
    Fy, Fz     N, mN, uN

A unit of another quantity, or one not in the table, is refused naming the column. Values in the
canonical unit are not touched (bit for bit); others are multiplied by the factor (:func:`scale_blocks`,
applied once to every block a source yields, before any check). Without a unit, :func:`implausible`
names columns whose magnitudes look like another unit for the model the log is read for (a displacement
in metres reads as 1e-6 of the model's stroke), and :func:`order_warnings` a log read by position whose
voltage columns carry the model's displacement range.
"""

from __future__ import annotations

import math
import re
from typing import Iterator, Mapping

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.logs.blocks import PendingError, RawBlock, column_views

__all__ = ["QUANTITY", "unit_factor", "split_unit", "scale_blocks", "implausible", "order_warnings"]

#: canonical column -> the unit it is held in
QUANTITY: Mapping[str, str] = {"t": "s", "Uy": "V", "Uz": "V", "y": "um", "z": "um", "Fy": "mN", "Fz": "mN"}

_FACTORS: Mapping[str, Mapping[str, float]] = {
    "s": {"s": 1.0, "ms": 1e-3, "us": 1e-6},
    "V": {"V": 1.0, "mV": 1e-3},
    "um": {"m": 1e6, "mm": 1e3, "um": 1.0, "nm": 1e-3},
    "mN": {"N": 1e3, "mN": 1.0, "uN": 1e-3},
}
# other spellings of the same units (after micro signs are turned into "u")
_ALIASES = {"sec": "s", "v": "V", "mv": "mV", "n": "N", "mn": "mN", "un": "uN", "micron": "um"}
_UNIT_SUFFIX = re.compile(r"^(.*?)\s*(?:\[([^\[\]]*)\]|\(([^()]*)\))\s*$")
# magnitudes (in the canonical unit) beyond which a column without a unit looks like another unit
_PLAUSIBLE = {"V": (0.0, 1e3), "um": (1e-3, 1e4)}  # (a voltage near 0 V is a log at rest, not another unit)
_VOLTAGE_RANGE = 10.0  # V: the drive range of the model (+-10 V)
# against the model's ranges: beyond 100x a range is another unit (mV, nm: 1000x), and so is a displacement
# under 1/100 of what the model predicts for the log's voltages (mm: 1e-3, m: 1e-6)
_LARGE, _SMALL = 100.0, 1e-2


def unit_factor(unit: str | None, canon: str, where: str) -> float:
    """The factor that turns values in ``unit`` into the canonical unit of column ``canon``; 1.0 when no
    unit is given (``None`` or blank). LogError naming ``where`` (file and column) for a unit that is
    unknown or of another quantity."""
    if unit is None or not unit.strip():
        return 1.0
    q = QUANTITY[canon]
    u = unit.strip().replace("\u00b5", "u").replace("\u03bc", "u")
    u = _ALIASES.get(u, u)
    if u in _FACTORS[q]:
        return _FACTORS[q][u]
    expected = ", ".join(_FACTORS[q])
    if any(u in tab for tab in _FACTORS.values()):
        raise LogError(f"{where}: unit {unit!r} is not a unit of {canon} (expected {expected})")
    raise LogError(f"{where}: unknown unit {unit!r} (expected {expected})")


def split_unit(name: str) -> tuple[str, str | None]:
    """``"y [mm]"`` or ``"y (mm)"`` -> ``("y", "mm")``; a name without such a suffix -> ``(name, None)``."""
    m = _UNIT_SUFFIX.match(name)
    if not m or not m.group(1).strip():
        return name, None
    return m.group(1).strip(), (m.group(2) if m.group(2) is not None else m.group(3)).strip()


def _scale(raw: RawBlock, factors: Mapping[str, float]) -> None:
    views = column_views(raw)
    for canon, k in factors.items():
        if canon in views:
            views[canon] *= k


def scale_blocks(blocks: Iterator[RawBlock], factors: Mapping[str, float]) -> Iterator[RawBlock]:
    """The blocks of a source with each column multiplied by its factor (canonical -> factor; those of 1
    are left out, so values already in the canonical unit are untouched). Every block is a fresh one the
    source filled, scaled in place once; rows carried by a PendingError are scaled too."""
    factors = {c: k for c, k in factors.items() if k != 1.0}
    if not factors:
        yield from blocks
        return
    try:
        while True:
            try:
                raw = next(blocks)
            except StopIteration:
                return
            except PendingError as p:
                if p.raw is not None and len(p.raw):
                    _scale(p.raw, factors)
                raise
            _scale(raw, factors)
            yield raw
    finally:
        close = getattr(blocks, "close", None)
        if close is not None:
            close()


def implausible(raws: list[RawBlock], columns: Mapping[str, str], units: Mapping[str, str], path: str,
                ranges: Mapping[str, float] | None = None) -> list[str]:
    """Warnings for columns without a unit in the file whose largest magnitude over ``raws`` (the first
    samples) looks like another unit.

    With ``ranges`` (the model's: canonical column -> largest magnitude,
    :func:`~piezo_uio.hysteresis.front_end.model_ranges`; a column it leaves out has the fixed
    ranges): a voltage beyond 100x the model's voltage
    range (a log in mV), a displacement beyond 100x the model's
    displacement range (nm), or under 1/100 of what the model predicts for the log's voltages (its
    displacement range scaled by the log's largest voltage over the voltage range: a log in m reads as
    1e-6 of it, in mm as 1e-3). Without them, fixed ranges: voltages up to 1 kV, displacements of 1 nm to
    1 cm."""
    out = []
    ranges = ranges or {}
    drive = _most([_largest(raws, c) / ranges[c] for c in ("Uy", "Uz") if c in ranges])
    for canon in ("Uy", "Uz", "y", "z"):
        if canon not in columns or units.get(canon):
            continue
        q = QUANTITY[canon]
        m = _largest(raws, canon)
        if not math.isfinite(m) or m == 0.0:
            continue
        if canon in ranges:
            lo = 0.0 if q == "V" or not math.isfinite(drive) else _SMALL * ranges[canon] * min(drive, 1.0)
            hi = _LARGE * ranges[canon]
            what = f"for the model (range {ranges[canon]:.3g} {q})"
        else:
            (lo, hi), what = _PLAUSIBLE[q], f"in {q}"
        if lo <= m <= hi:
            continue
        hint = {"V": "mV", "um": "m or mm" if m < lo else "nm"}[q]
        out.append(f"{path}: column {columns[canon]}: no unit given and its largest magnitude {m:.3g} is "
                   f"implausible {what} (is it in {hint}?); give the unit in the file, e.g. "
                   f"'{canon} [{q}]'")
    return out


def _largest(raws: list[RawBlock], canon: str) -> float:
    with np.errstate(invalid="ignore"):
        vals = [np.abs(v[np.isfinite(v)]) for v in (column_views(r).get(canon) for r in raws) if v is not None]
    return max((float(v.max()) for v in vals if v.size), default=math.nan)


def _most(values: list[float]) -> float:
    """The largest of the finite ``values``; NaN when there is none (a column missing or all invalid)."""
    return max((v for v in values if math.isfinite(v)), default=math.nan)


def order_warnings(raws: list[RawBlock], path: str, ranges: Mapping[str, float] | None = None) -> list[str]:
    """Warnings for a log read by position (a plain .npy, a .mat matrix) whose first samples contradict
    the order t, Uy, Uz, y, z.

    With ``ranges`` (the model's, :func:`~piezo_uio.hysteresis.front_end.model_ranges`): the voltage
    columns carry the model's displacement range and the displacement columns its voltage range, a
    better fit by more than 10x (the sum of the log ratios to the two ranges; when the two ranges are
    within ~3x of each other the data cannot tell), or a voltage column beyond twice the model's voltage
    range while the displacements stay within it. Without them: the same with the +-10 V drive range."""
    u = _most([_largest(raws, "Uy"), _largest(raws, "Uz")])
    d = _most([_largest(raws, "y"), _largest(raws, "z")])
    if not (math.isfinite(u) and math.isfinite(d) and u > 0 and d > 0):
        return []
    if ranges and all(c in ranges for c in ("Uy", "Uz", "y", "z")):
        vr, dr = max(ranges["Uy"], ranges["Uz"]), max(ranges["y"], ranges["z"])
        as_is = abs(math.log(u / vr)) + abs(math.log(d / dr))
        swapped = abs(math.log(u / dr)) + abs(math.log(d / vr))
        # (or, as without a model, voltages beyond twice the voltage range while the displacements stay
        # within it: the swap of a log at a fraction of full drive, which the first test can miss)
        contradicted = swapped + math.log(10.0) < as_is or (u > 2 * vr and d <= vr)
        reach = (f"{u:.3g}, about the model's displacement range ({dr:.3g} um), and the displacements {d:.3g}, "
                 f"about its voltage range ({vr:.3g} V)")
    else:
        contradicted = u > 2 * _VOLTAGE_RANGE and d <= _VOLTAGE_RANGE
        reach = f"{u:.3g} and the displacements only {d:.3g}"
    if not contradicted:
        return []
    return [f"{path}: the columns are read by position (t, Uy, Uz, y, z[, Fy, Fz]) but the voltage "
            f"columns reach {reach}: are the columns in another "
            "order? Name them with --columns (e.g. Uy=data:4) or save a structured array"]
