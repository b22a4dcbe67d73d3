"""The verdict of an identification, in plain words: the model chosen, its held-out error in mN per axis,
the null-force error it implies, and the one action that would improve it (or that nothing in the logs
would). The first lines of ``identify``'s report (:mod:`piezo_uio.identification.report`).

The force error of an axis comes from the two transfers into its output (Fy: yy and yz): the held-out
error of each (um / the direct compliance: the model error that the observer reads as force) over the
quasi-static logs. With both voltages moving they add: RMS as independent errors (root of the sum of
squares), the maximum as the worst case (the sum). A null-force log (the voltages move, no contact)
shows exactly that error as an estimated force.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

from piezo_uio.model.conventions import TRANSFERS

__all__ = ["verdict_lines", "axis_errors", "NOISE_FACTOR", "OVERFIT_FACTOR", "COMPLIANCE_REL_STDERR"]

#: a held-out error within this factor of the sensor noise (the push fit's residual) is the noise floor
NOISE_FACTOR = 3.0
#: a held-out error this many times the fit's own: the class is fitted to what one log shows, not general
OVERFIT_FACTOR = 3.0
#: a relative standard error of a direct compliance above this: more pushes pay
COMPLIANCE_REL_STDERR = 0.01


def _chosen_rows(report: Mapping[str, Any]) -> dict:
    """{key: the chosen row of the class table} (None where there is no table)."""
    out = {}
    for key in TRANSFERS:
        rows = (report.get("hysteresis_selection") or {}).get(key) or []
        out[key] = next((r for r in rows if r.get("chosen")), None)
    return out


def axis_errors(report: Mapping[str, Any]) -> dict:
    """{"Fy": (rms_mN, max_mN), "Fz": ...}: the held-out error of the two transfers into each output,
    added (RMS: root of the sum of squares; max: the sum); None where a figure is missing."""
    rows = _chosen_rows(report)
    out = {}
    for i, ax in enumerate("yz"):
        keys = [ax + "y", ax + "z"]
        rms = [rows[k] and rows[k].get("heldout_rms_mN") for k in keys]
        mx = [rows[k] and rows[k].get("heldout_max_mN") for k in keys]
        out["F" + ax] = (math.sqrt(sum(r * r for r in rms)) if None not in rms else None,
                         sum(mx) if None not in mx else None)
    return out


def _unvalidated(report) -> list[str]:
    """The transfers whose class could not be chosen on held-out data (a log too short to hold out)."""
    return [k for k in TRANSFERS
            if str((report.get("hysteresis") or {}).get(k, {}).get("selection", "")).startswith("none")]


def _classes(report) -> str:
    by_class: dict[str, list[str]] = {}
    for key in TRANSFERS:
        h = (report.get("hysteresis") or {}).get(key) or {}
        if h:
            by_class.setdefault(f"{h.get('class', 'pi')} {h.get('size', '')}".strip(), []).append(key)
    return "; ".join(f"{c} ({', '.join(keys)})" for c, keys in by_class.items())


def _action(report, errors, unvalidated) -> str:
    """The one action that would improve the model most, in plain words."""
    if unvalidated:
        return ("record the quasistatic-y and quasistatic-z profiles of 'piezo-uio excitation' (held steps, "
                "then a 5-period decaying sine) and identify again: the class is then chosen on held-out data")
    mp = report.get("minimum_phase") or {}
    if mp and not mp.get("strongly_detectable", True):
        return ("design the observer with --method kalman (uio and inverse refuse a model that is not "
                "strongly detectable); step logs with less sensor lag or noise would make it invertible")
    comp = report.get("compliance") or {}
    if comp.get("stderr") is not None:
        rel = max(comp["stderr"][i][i] / abs(comp["value"][i][i]) for i in range(2))
        if rel > COMPLIANCE_REL_STDERR:
            return (f"add pushes (more force levels, up to the largest forces of use): the compliance's "
                    f"standard error is {100 * rel:.2g} % of its value")
    rows = _chosen_rows(report)
    worst = max((r for r in rows.values() if r), key=lambda r: r.get("heldout_rms_um") or 0.0, default=None)
    if worst is not None and worst.get("fit_rms_um") and \
            worst["heldout_rms_um"] > OVERFIT_FACTOR * worst["fit_rms_um"] and \
            (max((e[1] or 0.0) for e in errors.values()) > 0.1):
        return (f"record a longer quasi-static log ('piezo-uio excitation --periods 10'): the held-out error is "
                f"{worst['heldout_rms_um'] / worst['fit_rms_um']:.2g} x the fit's, the loops seen once do not "
                "pin the model down")
    noise = comp.get("rms_um")
    if noise and worst is not None and worst["heldout_rms_um"] <= NOISE_FACTOR * max(noise):
        return ("none in these logs: the held-out error is at the sensor's noise (the push fit's residual "
                f"{max(noise):.2g} um)")
    return ("record the quasi-static logs over the whole voltage range the controller will use and with more "
            "periods ('piezo-uio excitation --amplitude V --periods N'): the held-out error is above the sensor's "
            "noise")


def _mN(v) -> str:
    return "-" if v is None else f"{v:.2g}" if abs(v) < 0.01 else f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}"


def verdict_lines(report: Mapping[str, Any]) -> list[str]:
    """The verdict: the first lines of the report, in plain words."""
    errors = axis_errors(report)
    unvalidated = _unvalidated(report)
    chosen = _classes(report)
    comp = report.get("compliance") or {}
    source = "given (--compliance)" if comp.get("source") == "given" else "from the pushes"
    lines = []
    y, z = errors["Fy"], errors["Fz"]
    if unvalidated:
        logs = report.get("logs") or {}
        periods = ", ".join(f"{lab} {logs[k]['periods']:g}" for k, lab in (("sine_y", "quasistatic-y"),
                                                                           ("sine_z", "quasistatic-z"))
                            if k in logs and "periods" in logs[k])
        lines.append("verdict: NOT VALIDATED: the quasi-static logs are too short to hold a part out "
                     f"({periods} periods): the hysteresis class was neither chosen nor checked")
        lines.append(f"  chosen: D(s) order {report.get('order')}; Gamma {chosen}, fitted on every sample (on an "
                     f"actuator outside this class, expect errors of mN); compliance {source}")
        lines.append(f"  fit error (nothing held out), as force: Fy {_mN(y[0])} mN RMS (max {_mN(y[1])}), "
                     f"Fz {_mN(z[0])} mN RMS (max {_mN(z[1])})")
    else:
        lines.append(f"verdict: a null-force estimate within about {_mN(y[1])} / {_mN(z[1])} mN (Fy / Fz), "
                     f"{_mN(y[0])} / {_mN(z[0])} mN RMS")
        lines.append(f"  chosen: D(s) order {report.get('order')}; Gamma {chosen}; compliance {source}")
        lines.append(f"  held-out error of the quasi-static logs, as force: Fy {_mN(y[0])} mN RMS (max "
                     f"{_mN(y[1])}), Fz {_mN(z[0])} mN RMS (max {_mN(z[1])})")
        lines.append("    (the model's error read as force: what a null-force log, voltages and no contact, shows)")
    lines.append(f"  to improve it: {_action(report, errors, unvalidated)}")
    return lines
