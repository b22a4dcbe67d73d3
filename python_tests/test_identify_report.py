"""identify's report reads verdict first: the model chosen, its held-out error in mN per axis, the null-force
error it implies and the one action that would improve it; logs that cannot validate a class say so
first and name the excitation profile to record; the tables keep one transfer order and cut no cell; a
quasi-static log's periods are its sine's."""

from __future__ import annotations

import re

import numpy as np
import pytest

from piezo_uio.identification.checks import check_sine_log
from piezo_uio.identification.excitation import quasistatic_profile
from piezo_uio.identification.report import format_identification_report
from piezo_uio.identification.verdict import axis_errors, verdict_lines
from piezo_uio.logs import LogChunk

KEYS = ("yy", "yz", "zy", "zz")


def _row(cls, size, fit_um, held_um, held_mn, max_mn, chosen=False):
    return {"class": cls, "size": size, "parameters": size, "fit_rms_um": fit_um, "heldout_rms_um": held_um,
            "heldout_max_um": max_mn, "heldout_rms_mN": held_mn, "heldout_max_mN": max_mn, "chosen": chosen}


def _report(selection="held-out: every third run", heldout=0.05, fit=0.04, noise=0.01):
    """A report as identify_from_chunks writes it, the figures chosen by the test."""
    table = {k: [_row("pi", 15, 0.9, 2.0, 2.4, 5.1), _row("everett+creep", 24, fit, heldout, heldout / 0.84,
                                                          4 * heldout / 0.84, chosen=True)] for k in KEYS}
    # the dict in the order the fit loops run (input, then output): the report must not follow it
    table = {k: table[k] for k in ("yy", "zy", "yz", "zz")}
    hyst = {k: {"class": "everett+creep", "size": 24, "selection": selection, "rms_um": fit, "range_um": 70.0,
                "rms_pct_range": 0.02, "offset_um": 0.0, "sign": 1, "step_gain_from_pi_um_per_V": 5.7,
                "step_gain_measured_um_per_V": 5.8} for k in ("yy", "zy", "yz", "zz")}
    dyn = {k: {"chosen": "oe", "armax": {"fit_pct": 93.7}, "oe": {"fit_pct": 95.6, "resonances_hz_zeta": [(512.0, 0.007)],
                                                                  "real_poles_hz": [626.6]},
               "step_static_gain_um_per_V": 5.79} for k in KEYS}
    sel = {"margin": 5e-4, "chosen": 0, "reason": "order 3, mixed: the best", "notes": [
        "the chosen fit sits on a bound of its parametrisation (yy: zero at the 4/Ts bound): the model class misses "
        "a dynamic"],
        "candidates": [{"order": 3, "method": "mixed", "constrained": [], "fit_pct": 95.0, "fit_pct_min": 89.0,
                        "max_zero_abs": 0.998, "invertible": True, "on_bound": True, "note": ""},
                       {"order": 4, "method": "armax", "constrained": [], "fit_pct": None, "fit_pct_min": None,
                        "max_zero_abs": None, "invertible": False, "on_bound": False,
                        "note": "no usable armax fit for yz, zy (no continuous-time equivalent or the fit failed)"}]}
    logs = {"sine_y": {"file": "quasistatic_y.csv", "samples": 10, "amplitude_V": 7.0, "frequency_hz": 0.1,
                       "periods": 5.0}}
    return {"sample_time": 5e-5, "order": 3, "order_requested": None, "n_hysterons": None,
            "hysteresis_classes": ["pi", "everett+creep"], "method": "auto", "logs": logs, "dynamics": dyn,
            "selection": sel, "hysteresis_selection": table, "hysteresis": hyst,
            "minimum_phase": {"strongly_detectable": True},
            "compliance": {"source": "pushes", "value": [[0.84, 0.035], [0.024, 1.06]],
                           "stderr": [[1e-4, 1e-4], [1e-4, 2e-4]], "rms_um": [noise, noise]},
            "figures": [], "warnings": []}


def test_the_report_opens_with_its_verdict_in_mN_per_axis():
    rep = _report()
    text = format_identification_report(rep)
    first = text.splitlines()[0]
    assert first.startswith("verdict: a null-force estimate within about")
    err = axis_errors(rep)
    # Fy: the transfers into y (yy and yz) added: RMS as independent errors, max as the worst case
    one = 0.05 / 0.84  # each transfer's held-out RMS in mN (the table's figure); its max is 4 x that
    assert err["Fy"][0] == pytest.approx(np.hypot(one, one), rel=1e-12)  # (rounding only)
    assert err["Fy"][1] == pytest.approx(8 * one, rel=1e-12)  # 4 + 4: the worst case adds the maxima
    assert f"{err['Fy'][1]:.3f} / {err['Fz'][1]:.3f} mN (Fy / Fz)" in first
    head = "\n".join(text.splitlines()[:5])
    assert "Gamma everett+creep 24 (yy, yz, zy, zz)" in head and "compliance from the pushes" in head
    assert "to improve it: " in head


@pytest.mark.parametrize("case,words", [
    ({"heldout": 0.3, "fit": 0.03}, "record a longer quasi-static log"),  # held out 10 x the fit's
    ({"heldout": 0.02, "fit": 0.018, "noise": 0.01}, "none in these logs"),  # at the sensor's noise
])
def test_the_one_action_in_plain_words(case, words):
    action = [ln for ln in verdict_lines(_report(**case)) if "to improve it" in ln][0]
    assert words in action, action


def test_logs_that_cannot_validate_a_class_say_so_first_and_name_the_profile():
    rep = _report(selection="none: 3 monotone runs of the voltage (< 6: nothing can be held out)")
    rep["logs"]["sine_y"]["periods"] = 1.25
    lines = format_identification_report(rep).splitlines()
    assert lines[0].startswith("verdict: NOT VALIDATED") and "1.25 periods" in lines[0]
    action = next(ln for ln in lines if "to improve it" in ln)
    assert "quasistatic-y" in action and "piezo-uio excitation" in action
    assert "fit error (nothing held out)" in "\n".join(lines[:4])


def test_tables_keep_one_transfer_order_and_cut_no_cell():
    text = format_identification_report(_report())
    rows = [ln.split()[0] for ln in text.splitlines() if re.match(r"^\s+(yy|yz|zy|zz)\s", ln)]
    # every table lists yy, yz, zy, zz in that order (the D(s) table, the class table, the chosen classes)
    blocks = [rows[i:i + 4] for i in range(0, len(rows), 4) if len(set(rows[i:i + 4])) == 4]
    assert blocks and all(b == list(KEYS) for b in blocks), rows
    cls = [ln.split()[0] for ln in text.splitlines() if re.match(r"^\s+(yy|yz|zy|zz)\s+(pi|everett)", ln)]
    assert cls[:8] == [k for k in KEYS for _ in range(2)], cls  # the class table (2 classes per transfer)
    assert cls[8:] == list(KEYS), cls  # the chosen classes
    # the note that was cut at 40 characters is whole, as a footnote of its cell
    assert "no usable armax fit for yz, zy (no continuous-time equivalent or the fit failed)" in text
    assert "[1]" in text
    # the selection's note says whether it matters
    note = next(ln for ln in text.splitlines() if "sits on a bound" in ln)
    assert "does it matter" in note


def test_a_given_compliance_is_reported_as_given():
    rep = _report()
    rep["compliance"] = {"source": "given", "value": [[0.84, 0.035], [0.024, 1.06]],
                         "pushes": [[0.85, 0.03], [0.02, 1.05]]}
    text = format_identification_report(rep)
    assert "compliance given (--compliance)" in text.splitlines()[1]
    assert "as given (--compliance)" in text and "(pushes 0.85000)" in text


@pytest.mark.parametrize("periods,frequency,hold", [(5.0, 0.1, 1.5), (2.0, 2.0, 0.1), (10.0, 0.2, 1.0)])
def test_a_quasistatic_profile_has_the_periods_it_was_made_with(periods, frequency, hold):
    """A 5-period log is 5 (the held creep steps before the sine are not periods). (Ts 0.5 ms: the same
    profile in a tenth of the samples.)"""
    Ts = 5e-4
    u = quasistatic_profile(Ts, 7.0, frequency, periods, hold)
    U = np.column_stack([u, np.zeros_like(u)])
    chunk = LogChunk(t=np.arange(u.size) * Ts, U=U, delta=np.column_stack([4 * u, 0.1 * u]), F=None, first_row=0)
    assert check_sine_log(chunk, "y", "log")["periods"] == periods


def test_the_papers_sine_is_one_and_a_quarter_periods():
    Ts = 5e-5
    t = np.arange(int(1.25 / 0.1 / Ts)) * Ts
    u = 10 * np.sin(2 * np.pi * 0.1 * t)
    U = np.column_stack([u, np.zeros_like(u)])
    chunk = LogChunk(t=t, U=U, delta=np.column_stack([4 * u, 0.1 * u]), F=None, first_row=0)
    assert check_sine_log(chunk, "y", "log")["periods"] == 1.25
