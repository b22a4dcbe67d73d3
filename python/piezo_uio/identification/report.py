"""The identification report: its JSON form (stored in the model's metadata) and its printed summary,
verdict first (:mod:`piezo_uio.identification.verdict`), then the tables, every one in the transfer order
yy, yz, zy, zz."""

from __future__ import annotations

import os
from typing import Any, Mapping

from piezo_uio.identification.checks import LOG_LABELS
from piezo_uio.identification.hysteresis_fit import format_class_table
from piezo_uio.identification.selection import format_selection
from piezo_uio.identification.verdict import verdict_lines
from piezo_uio.model.model import TRANSFERS

__all__ = ["format_identification_report"]


def format_identification_report(report: Mapping[str, Any], warnings: bool = True) -> str:
    """The printed summary of :func:`identify_model`'s report: the verdict, then the tables.
    ``warnings``: end with the report's warnings (False when the caller prints them itself)."""
    nh = report.get("n_hysterons")
    lines = verdict_lines(report)
    lines += [f"identification: Ts = {report['sample_time'] * 1e6:.4g} us, D order {report['order']}"
             + (" (chosen)" if report.get("order_requested", report["order"]) is None else "") + ", "
             f"Gamma classes {', '.join(report.get('hysteresis_classes', ['pi']))}"
             + (f" ({nh} hysterons)" if nh else "") + f", D estimator {report.get('method', 'auto')}"]
    lines.append("logs:")
    for k, info in report["logs"].items():
        extra = []
        if "amplitude_V" in info:
            extra.append(f"{info['amplitude_V']:.4g} V")
        if "frequency_hz" in info:
            extra.append(f"{info['frequency_hz']:.4g} Hz, {info['periods']:.3g} periods")
        if "max_force_mN" in info:
            extra.append(f"max force {info['max_force_mN']:.4g} mN")
        lines.append(f"  {LOG_LABELS.get(k, k):14s} {info['file']}: {info['samples']} samples, " + ", ".join(extra))
    lines.append("D(s) from the steps (simulation fit %, chosen estimator; resonance wn [Hz] / zeta; real pole [Hz]):")
    lines.append("  key   ARMAX fit %   OE fit %   chosen  resonance        real pole  step gain [um/V]")
    for key in TRANSFERS:
        d = report["dynamics"][key]
        ch = d[d["chosen"]]
        res = ch["resonances_hz_zeta"]
        rs = ", ".join(f"{w:.2f}/{z:.4f}" for w, z in res) or "-"
        rp = ", ".join(f"{p:.1f}" for p in ch["real_poles_hz"]) or "-"
        oe = f"{d['oe']['fit_pct']:10.4f}" if d["oe"] else "    failed"
        lines.append(f"  {key}  {d['armax']['fit_pct']:12.4f} {oe}   {d['chosen']:6s}  {rs:15s}  {rp:9s}  "
                     f"{d['step_static_gain_um_per_V']:.4f}")
    if report.get("selection"):
        lines += format_selection(report["selection"])
    if report.get("hysteresis_selection"):
        lines += format_class_table({k: report["hysteresis_selection"][k] for k in TRANSFERS
                                     if k in report["hysteresis_selection"]}, best_only=True)
        for key in TRANSFERS:
            h = report["hysteresis"].get(key, {})
            if str(h.get("selection", "")).startswith("none"):
                lines.append(f"  {key}: no selection ({h['selection'][6:]}; the 'held-out' columns are the fit)")
    lines.append("Gamma from the quasi-static logs (chosen class, excitation samples; the initial state as the "
                 "remanent displacement of an earlier excursion):")
    lines.append("  key   class            RMS [um]   range [um]   RMS % of range   offset [um]   sign   "
                 "gain at step [um/V] Gamma / step   remanent [um] (excursion [V])")
    for key in TRANSFERS:
        h = report["hysteresis"][key]
        cls = f"{h.get('class', 'pi')} {h.get('size', h.get('n_hysterons', ''))}"
        lines.append(f"  {key}  {cls:15s} {h['rms_um']:9.4f}   {h['range_um']:10.3f}   {h['rms_pct_range']:14.3f}   "
                     f"{h['offset_um']:11.4f}   {'+' if h['sign'] > 0 else '-':>4s}   "
                     f"{h['step_gain_from_pi_um_per_V']:.4f} / {h['step_gain_measured_um_per_V']:.4f}   "
                     f"{h.get('remanent_um', 0.0):+.4f} ({h.get('initial_excursion_V', 0.0):+.3g})")
    if report.get("voltage_range"):
        vr = report["voltage_range"]
        lines.append("calibrated voltage range: " + ", ".join(f"{k} [{v[0]:.4g}, {v[1]:.4g}] V" for k, v in vr.items())
                     + " (estimate warns when a log leaves it)")
    c = report["compliance"]
    if c.get("source") == "given":
        lines.append("compliance s_p [um/mN] as given (--compliance)"
                     + (", the pushes' fit beside it for comparison:" if c.get("pushes") else ":"))
        for i, out in enumerate("yz"):
            lines.append("  " + "   ".join(f"s_{out}{'yz'[j]} = {c['value'][i][j]:.5f}"
                                           + (f" (pushes {c['pushes'][i][j]:.5f})" if c.get("pushes") else "")
                                           for j in range(2)))
    else:
        lines.append("compliance s_p [um/mN] (+- standard error) from the pushes:")
        for i, out in enumerate("yz"):
            lines.append("  " + "   ".join(f"s_{out}{'yz'[j]} = {c['value'][i][j]:.5f} +- {c['stderr'][i][j]:.2g}"
                                           for j in range(2)) + f"   (residual RMS {c['rms_um'][i]:.4f} um)")
    if report.get("figures"):
        lines.append("figures: " + ", ".join(os.path.basename(f) for f in report["figures"]))
    for w in (report.get("warnings") or ()) if warnings else ():
        lines.append(f"WARNING: {w}")
    return "\n".join(lines)
