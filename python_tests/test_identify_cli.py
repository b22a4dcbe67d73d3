"""`piezo-uio identify` and `piezo-uio export-header` from the command line."""

from __future__ import annotations

import json

import numpy as np

from piezo_uio.cli import main
from piezo_uio.model.model import Model
from sizes import FULL


def _identify_args(logs, out, *extra):
    return ["identify", "--step-y", logs["step_y"], "--step-z", logs["step_z"], "--sine-y", logs["sine_y"],
            "--sine-z", logs["sine_z"], "--push-y", logs["push_y"], "--push-z", logs["push_z"], "-o", str(out), *extra]


#: The subject here is the command (files, report, plots, the calibration -> firmware path), not the choice
#: among identify's hysteresis classes (test_identify_hysteresis, test_labsim): two classes instead of
#: all six keep the class selection and the --hysteresis option in the path, leave out the costly
#: Preisach + creep fits (minutes on 2 cores), and api+creep, a version 2 front end, can win. For the
#: same reason one D(s) order (--order 3) instead of the comparison of 3 and 4 (test_identify_selection).
CLASSES = "pi,api+creep"


def test_identify_writes_a_model_with_its_report_and_plots(tmp_path, lab_logs, capsys):
    out = tmp_path / "model.json"
    # --report's figures (about half of this test's time) under pytest --full; the quick run's lab
    # end-to-end (test_labsim) draws the same identify figures
    report = ["--report", str(tmp_path / "report")] if FULL else []
    assert main(_identify_args(lab_logs, out, *report, "--hysteresis", CLASSES, "--order", "3")) == 0
    printed = capsys.readouterr().out
    assert "compliance" in printed and "fit" in printed.lower()
    model = Model.load(out)
    assert "identification" in model.metadata
    assert model.metadata["identification"]["order"] == 3
    # the classes asked for, and only those, were compared (held out) on every transfer
    for key, table in model.metadata["identification"]["hysteresis_selection"].items():
        assert {r["class"] for r in table} == set(CLASSES.split(",")), key
        assert sum(r["chosen"] for r in table) == 1, key
    if FULL:
        figures = sorted(p.suffix for p in (tmp_path / "report").iterdir())
        assert figures and figures == [".png"] * len(figures)
    else:
        assert not (tmp_path / "report").exists()
    # The identified model designs and exports (the whole calibration -> firmware path), whatever
    # hysteresis classes identify chose: a version 2 front end goes into the header too.
    assert main(["design", str(out), "-o", str(tmp_path / "obs.json"), "-q"]) == 0
    assert main(["export-header", str(tmp_path / "obs.json"), "-o", str(tmp_path / "p.hpp"), "-q"]) == 0
    if set(model.hysteresis_kinds().values()) != {"pi"} or any(
            getattr(p, "creep", None) for p in model.hysteresis.values()):
        assert "PIEZO_UIO_PARAMS_HAS_FRONT_END" in (tmp_path / "p.hpp").read_text()
    assert "constexpr" in (tmp_path / "p.hpp").read_text()


def test_identify_refuses_a_log_given_in_the_wrong_role(tmp_path, lab_logs, capsys):
    logs = dict(lab_logs)
    logs["step_y"], logs["step_z"] = lab_logs["step_z"], lab_logs["step_y"]
    assert main(_identify_args(logs, tmp_path / "m.json")) == 1
    err = capsys.readouterr().err.strip()
    # one error line (stderr also holds the progress line of the stage that ended before it: reading)
    errors = [ln for ln in err.splitlines() if ln.startswith("piezo-uio: error:")]
    assert len(errors) == 1 and "step" in errors[0], err
    assert all(ln.startswith(("piezo-uio: error:", "identify: ")) for ln in err.splitlines()), err
    assert not (tmp_path / "m.json").exists()


def test_export_header_rejects_a_bad_observer_file(tmp_path, capsys):
    (tmp_path / "obs.json").write_text(json.dumps({"format": "piezo_uio.observer", "version": 1}))
    assert main(["export-header", str(tmp_path / "obs.json"), "-o", str(tmp_path / "p.hpp")]) == 1
    assert "obs.json" in capsys.readouterr().err
    assert not (tmp_path / "p.hpp").exists()


def test_identify_with_a_known_compliance_needs_no_pushes(tmp_path, lab_logs, capsys, monkeypatch):
    """--compliance (four numbers, or a model / observer file): the push logs, the only ones that need a
    force sensor, are left out; the report opens with its verdict and says where the compliance came from.
    The current spellings (--quasistatic-y/z, --out-dir) throughout."""
    out = tmp_path / "m.json"
    args = ["identify", "--step-y", lab_logs["step_y"], "--step-z", lab_logs["step_z"], "--quasistatic-y",
            lab_logs["sine_y"], "--quasistatic-z", lab_logs["sine_z"], "--compliance", "0.84,0.035,0.024,1.06",
            "-o", str(out), "--hysteresis", "pi", "--order", "3", "--method", "oe"]
    titles = []
    if FULL:
        from piezo_uio import plots

        args += ["--out-dir", str(tmp_path / "figs")]
        inner = plots.save_step_responses

        def kept(*a, **k):
            titles.append(k.get("title"))
            return inner(*a, **k)

        monkeypatch.setattr(plots, "save_step_responses", kept)
    assert main(args) == 0
    printed = capsys.readouterr().out
    if FULL:  # the step figure names the D(s) chosen (--order 3, --method oe)
        assert titles == ["Step responses: measured and identified D(s), order 3, output error"], titles
    lines = printed.splitlines()
    assert lines[0].startswith("verdict: ") and "mN" in lines[0]
    assert "compliance given (--compliance)" in "\n".join(lines[:3])
    assert "quasistatic-y" in printed and "sine-y" not in printed
    model = Model.load(out)
    np.testing.assert_array_equal(model.compliance, [[0.84, 0.035], [0.024, 1.06]])
    assert model.metadata["identification"]["compliance"]["source"] == "given"
    if FULL:  # no pushes: no push figure; the hysteresis figure titled with the class chosen
        assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == ["identify_hysteresis.png",
                                                                        "identify_steps.png"]
