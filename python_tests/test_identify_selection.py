"""identify's choice of D(s) order / estimator judged in discrete time (piezo_uio.identification.selection), on the
issue-12 case: lab-simulator logs whose sensor lag made the previous default identify write a model with a
sampled invariant zero near z = -1.12, which design refused with every method."""

from __future__ import annotations

import pytest

from piezo_uio.identification.identify import identify_model
from piezo_uio.identification.report import format_identification_report
from piezo_uio.identification.selection import zero_margin
from piezo_uio.model.model import TRANSFERS
from piezo_uio.observer.design import DesignError, design_observer
from piezo_uio.sim.labsim import LOG_NAMES, LabPlant, write_lab_logs

#: the pinned case: the lab simulator with its displacement sensor at 1.2 kHz (2nd-order Butterworth)
#: instead of 1.5 kHz, seed 0. Measured with the identify of the parent commit: the left-half-plane
#: fallback (every zero bounded at 4 / Ts) gave max |zero| 1.1186 (z = -1.119) and design refused uio,
#: inverse and kalman. (Cut-off 1 kHz gave 1.1239; 1.5, 2 and 3 kHz gave an invertible 0.9984.)
CASE = {"sensor_cutoff_hz": 1200.0}
SEED = 0
#: The subject here is the choice of D(s), made on the step logs (and s_p on the push logs) alone: the
#: quasi-static logs only feed Gamma. So the tests take short quasi-static logs (a 2 Hz decaying sine of
#: 2 periods, 0.1 s holds: the check accepts <= 2 Hz) and the classical PI alone instead of identify's
#: search over every hysteresis class (test_identify_hysteresis and test_labsim test that search). The
#: step and push logs, and so every candidate of the D(s) selection, are the same samples as with the
#: full-length protocol: write_lab_logs seeds each log by its place in the list, not by its length.
SHORT_SINE = {"sine_frequency": 2.0, "sine_periods": 2, "hold": 0.1}
CLASSES = "pi"


@pytest.fixture(scope="module", params=[pytest.param("order3", marks=pytest.mark.slow),
                                        pytest.param("orders", marks=pytest.mark.slow)])
def lag_case(request, tmp_path_factory):
    """identify on the lag case (~15 s each: pytest --full): "orders" compares D(s) of orders 3 and 4 as
    the default identify does; "order3" fits order 3 alone, where the issue's fallback lives (the
    left-half-plane fallback is tried at the lowest order only): the same candidates without order 4's.
    (The quick run's identify tests: test_identify, test_identify_cli and the lab end-to-end.)"""
    d = tmp_path_factory.mktemp("lab1200")
    logs = write_lab_logs(d, seed=SEED, plant=LabPlant(dict(CASE)), **SHORT_SINE)
    order = 3 if request.param == "order3" else None
    model, report = identify_model(*(logs[k] for k in LOG_NAMES), hysteresis=CLASSES, order=order)
    return model, report


def test_the_old_fallback_is_the_issue_case_and_is_flagged(lag_case):
    _, rep = lag_case
    sel = rep["selection"]
    old = [c for c in sel["candidates"] if c["order"] == 3 and c["method"] == "oe"
           and sorted(c["constrained"]) == sorted(TRANSFERS)]
    assert len(old) == 1
    c = old[0]
    # the issue's zero: real, just outside z = -1 (|z| 1.1186 measured), from zeros on the 4/Ts bound
    assert 1.05 < c["max_zero_abs"] < 1.2 and c["worst_zero"][0] < -1.0 and abs(c["worst_zero"][1]) < 1e-9
    assert not c["invertible"]
    assert c["on_bound"] and all("4/Ts bound" in f for f in c["on_bound"])


def test_not_invertible_model_is_written_with_a_warning_naming_what_works(lag_case):
    model, rep = lag_case
    sel = rep["selection"]
    print(format_identification_report(rep))
    margin = zero_margin(model.sample_time)
    for c in sel["candidates"]:  # every candidate is judged on its sampled force path
        assert c["invertible"] == (c["max_zero_abs"] is not None and c["max_zero_abs"] <= 1 - margin)
    chosen = sel["candidates"][sel["chosen"]]
    if chosen["invertible"]:  # (a change of the fits may find an invertible one: then uio must pass)
        assert design_observer(model).method == "uio"
        return
    # nothing invertible (measured: max |z| >= 1.6 for every unconstrained order 3 / 4 fit): the best fit
    # is written, and the warning says that design's uio / inverse refuse it and that kalman works
    usable = [c for c in sel["candidates"] if c["fit_pct"] is not None and c["max_zero_abs"] is not None]
    assert chosen["fit_pct"] >= max(c["fit_pct"] for c in usable) - 1e-9 or "Kalman" in sel["reason"]
    w = " ".join(rep["warnings"])
    assert "not strongly detectable" in w and "`design --method kalman` works on it (checked" in w
    assert "`design --method uio` and `--method inverse` will refuse it" in w
    text = format_identification_report(rep)
    assert "chosen: order" in text and "WARNING" in text and "max |z|" in text


def test_design_defaults_accept_the_model_and_refusals_name_what_works(lag_case):
    model, rep = lag_case
    obs = design_observer(model)  # the defaults: method auto
    assert obs.report["stable"]
    if rep["selection"]["candidates"][rep["selection"]["chosen"]]["invertible"]:
        assert obs.method == "uio"
        return
    assert obs.method == "kalman" and "not strongly detectable" in obs.report["method_choice"]
    assert obs.report["steady_state_gain_error"] < 1e-6
    with pytest.raises(DesignError) as exc:
        design_observer(model, method="uio")
    msg = str(exc.value)
    assert "z = -1" in msg or "z = " in msg
    assert "`design --method kalman` works on this model (checked" in msg


# (the default lab plant's invertible case: test_labsim.py::test_default_lab_plant_gives_an_invertible_model,
# on the end-to-end run's identify instead of one more identify here)


def test_cli_identify_prints_the_warnings_on_stderr_even_quiet(tmp_path, monkeypatch, capsys):
    import piezo_uio.identification.identify as ident
    from piezo_uio.cli import main
    from piezo_uio.model.paper import paper_model

    def fake(*_a, **_k):
        return paper_model(), {"warnings": ["the identified model is not strongly detectable: ..."]}

    monkeypatch.setattr(ident, "identify_model", fake)
    out = tmp_path / "m.json"
    args = ["identify", "-o", str(out), "-q"]
    for opt in ("--step-y", "--step-z", "--sine-y", "--sine-z", "--push-y", "--push-z"):
        args += [opt, "x.csv"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "piezo-uio: warning: the identified model is not strongly detectable" in err
    assert out.exists()
