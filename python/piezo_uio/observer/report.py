"""The design report as text, readable at a glance (``piezo-uio design``, :func:`format_design_report`).

The first line is the verdict: method, stable or not, force bandwidth, force noise, and the slowest
invariant zero (the lightly damped mode that no gain can move). Then the details, rounded: filter,
stability margin (of what), steady-state gain, noise gain, and the pole and zero tables, with conjugate
pairs on one line, repeated poles counted, and poles at z = 0 shown as deadbeat (they settle in one
sample; the s-plane frequency of a numerically tiny |z| means nothing).

Only the formatting lives here: the report data (the JSON in the observer file) is built by
:func:`piezo_uio.observer.figures.design_report` and is not changed.
"""

from __future__ import annotations

import math
from typing import Iterable

__all__ = ["format_design_report", "verdict_line"]

#: |z| below this is a deadbeat pole (z = 0 up to rounding; an exact ZOH cannot place it closer)
DEADBEAT_ABS_Z = 1e-6


def _g(x: float, digits: int = 3) -> str:
    """``x`` rounded to ``digits`` significant digits, without exponent for everyday magnitudes."""
    if x is None or not math.isfinite(x):
        return str(x)
    if x == 0:
        return "0"
    mag = abs(x)
    if 1e-3 <= mag < 1e6:
        decimals = max(0, digits - 1 - int(math.floor(math.log10(mag))))
        return f"{x:.{decimals}f}"
    return f"{x:.{digits - 1}e}"


def _pair(v, unit: str = "", digits: int = 3) -> str:
    """'a / b unit' for a per-axis pair (Fy / Fz)."""
    return f"{_g(v[0], digits)} / {_g(v[1], digits)}{(' ' + unit) if unit else ''}"


def _small_pair(v, unit: str) -> str:
    """'a / b unit' of two small figures in their unit (mN like every force), 2 significant digits and no
    exponent: 0.00047 / 0.00038 mN."""
    def one(x):
        if x is None or not math.isfinite(x):
            return str(x)
        return f"{x:.2e}" if x and abs(x) < 1e-6 else f"{float(f'{x:.2g}'):f}".rstrip("0").rstrip(".")

    return f"{one(v[0])} / {one(v[1])} {unit}"


def _is_deadbeat(row: dict) -> bool:
    return row.get("abs_z", 1.0) < DEADBEAT_ABS_Z


def _slowest(rows: list[dict]) -> dict | None:
    live = [r for r in rows if not _is_deadbeat(r)]
    return max(live, key=lambda r: r["abs_z"]) if live else None


def _describe_mode(r: dict) -> str:
    """'498 Hz, damping 0.008, decays in 40 ms' for one pole / zero row."""
    if _is_deadbeat(r):
        return "deadbeat (z = 0)"
    parts = []
    z_re, z_im = r["z"]
    if r.get("freq_hz") is not None:
        f = r["freq_hz"]
        if abs(z_im) > 1e-12:
            parts.append(f"{_g(f)} Hz")
        elif z_re > 0:
            parts.append(f"corner {_g(f)} Hz")
        else:  # a real negative z: the s-plane image is an alias at the Nyquist frequency
            parts.append(f"z = {_g(z_re)} (alternating)")
    if r.get("damping") is not None and abs(z_im) > 1e-12:
        parts.append(f"damping {_g(r['damping'], 2)}")
    tc = r.get("time_constant_s")
    if tc is None:
        parts.append("does not decay")
    elif tc > 0:
        parts.append(f"decays in {_g(tc * 1e3)} ms")
    return ", ".join(parts)


def verdict_line(report: dict) -> str:
    """One line: method, stable, force bandwidth, force noise, worst (slowest) invariant zero."""
    method = report.get("method", "?")
    if not report.get("stable", False):
        return (f"{method} observer: UNSTABLE (spectral radius {_g(report.get('spectral_radius', float('nan')), 6)} "
                f">= 1): do not use it")
    parts = [f"{method} observer: stable"]
    bw = report.get("force_bandwidth_hz")
    if bw is not None:
        parts.append(f"force bandwidth {_pair(bw, 'Hz')} (Fy / Fz)")
    en = report.get("expected_force_noise_rms_mN")
    if en is not None:
        parts.append(f"force noise {_small_pair(en, 'mN RMS')} at "
                     f"{report.get('noise_rms_um', float('nan')) * 1e3:g} nm sensor noise")
    zr = _slowest(report.get("invariant_zeros") or [])
    if zr is not None:
        parts.append(f"slowest invariant zero {_describe_mode(zr)}")
    return "; ".join(parts)


def _group_rows(rows: Iterable[dict]) -> list[tuple[dict, int, bool]]:
    """(row, count, conjugate pair) with conjugate pairs merged and equal rows (rounded) counted."""
    out: list[tuple[dict, int, bool]] = []
    keys: list[tuple] = []
    deadbeat = 0
    for r in rows:
        if _is_deadbeat(r):
            deadbeat += 1
            continue
        z_re, z_im = r["z"]
        pair = abs(z_im) > 1e-12
        key = (round(z_re, 6), round(abs(z_im), 6), pair)
        if key in keys:
            i = keys.index(key)
            row, n, p = out[i]
            out[i] = (row, n + 1, p)
        else:
            keys.append(key)
            out.append((r, 1, pair))
    grouped = []
    for row, n, pair in out:
        grouped.append((row, n // 2 if pair else n, pair))
    if deadbeat:
        grouped.append(({"abs_z": 0.0, "z": [0.0, 0.0]}, deadbeat, False))
    return grouped


def _table(lines: list[str], title: str, rows: list[dict]) -> None:
    lines.append(f"  {title} ({len(rows)}):")
    for row, n, pair in _group_rows(rows):
        what = "pair" if pair else ("real" if not _is_deadbeat(row) else "")
        count = f"{n} x " if n > 1 else ""
        if _is_deadbeat(row):
            lines.append(f"    {count}deadbeat (z = 0): settle{'s' if n == 1 else ''} in one sample")
            continue
        lines.append(f"    {count}{what}: {_describe_mode(row)}  (|z| = {row['abs_z']:.6f})")


def format_design_report(report: dict) -> str:
    """Human-readable text of a design report: the verdict line first, then the details."""
    lines = [verdict_line(report)]
    ts = report.get("sample_time")
    if ts is not None:
        lines.append(f"  sample time: {_g(ts * 1e6)} us")
    for key, label in (("method_choice", "method chosen"), ("structure", "structure"), ("filter", "force filter"), ("force_model", "force model"),
                       ("note", "note")):
        if report.get(key) is not None:
            lines.append(f"  {label}: {report[key]}")
    rho = report.get("spectral_radius")
    if rho is not None:
        margin = report.get("stability_margin", 1.0 - rho)
        st = "stable" if report.get("stable") else "UNSTABLE"
        lines.append(f"  stability of the complete observer (state + force filter): {st}, spectral radius "
                     f"{rho:.6f}; margin to the unit circle 1 - radius = {_g(margin)}")
    if report.get("cbf_condition_number") is not None:
        lines.append(f"  force path C B_F (2x2, inverted by the estimator): condition number "
                     f"{_g(report['cbf_condition_number'])}")
    if report.get("steady_state_gain") is not None:
        err = report.get("steady_state_gain_error")
        ss = report["steady_state_gain"]
        if err is not None and err < 1e-9:
            lines.append(f"  steady-state gain F -> Fhat: identity (largest deviation {err:.1e})")
        else:
            flat = ", ".join(_g(v, 4) for row in ss for v in row)
            lines.append(f"  steady-state gain F -> Fhat: [{flat}] (row by row; identity is exact tracking)")
    ng = report.get("force_noise_gain_mN_per_nm")
    if ng is not None:
        lines.append(f"  force-noise gain: {_small_pair(ng, 'mN RMS per nm RMS of sensor noise')} "
                     f"(Fy / Fz)")
    bw = report.get("force_bandwidth_hz")
    if bw is not None:
        lines.append(f"  force bandwidth (-3 dB of F -> Fhat): {_pair(bw, 'Hz')} (Fy / Fz)")
    _table(lines, "invariant zeros of (Ad, BF, C): poles of every exact inverse-dynamics estimator, no gain "
                  "moves them", report.get("invariant_zeros") or [])
    _table(lines, "observer poles (eigenvalues of Ao)", report.get("observer_poles") or [])
    return "\n".join(lines)
