"""A newcomer's walk through the command line: one name per thing (the old spellings still work, hidden),
design options refused where they cannot act, every warning printed once with its file named once, -q
keeping the warnings, the voltage check against the model's calibrated range, and a known compliance
in place of the pushes."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from piezo_uio.cli import _parser, main


def _log(path, volts=(11.0, 8.0), n=2000):
    from piezo_uio.logs import LogChunk, write_log_csv
    from piezo_uio.model.loader import load_model
    from piezo_uio.runtime.plant import Plant

    model = load_model("paper")
    t = np.arange(n) * model.sample_time
    U = np.column_stack([volts[0] * np.sin(2 * np.pi * 5 * t), volts[1] * np.sin(2 * np.pi * 5 * t)])
    write_log_csv(path, LogChunk(t=t, U=U, delta=Plant(model).simulate(U), F=np.zeros_like(U), first_row=0))
    return str(path)


@pytest.fixture
def calibrated(tmp_path):
    """The paper model with a calibrated voltage range of +-7 V, as identify writes it."""
    from piezo_uio.model.loader import load_model

    path = tmp_path / "m7.json"
    dataclasses.replace(load_model("paper"), voltage_range={"Uy": (-7.0, 7.0), "Uz": (-7.0, 7.0)}).save(str(path))
    return str(path)


def test_old_spellings_are_aliases_of_the_current_names():
    p = _parser()
    logs = ["--step-y", "a", "--step-z", "b", "--push-y", "e", "--push-z", "f", "-o", "m.json"]
    new = p.parse_args(["identify", *logs, "--quasistatic-y", "c", "--quasistatic-z", "d", "--out-dir", "R"])
    old = p.parse_args(["identify", *logs, "--sine-y", "c", "--sine-z", "d", "--report", "R"])
    assert (new.quasistatic_y, new.quasistatic_z, new.out_dir) == (old.quasistatic_y, old.quasistatic_z,
                                                                   old.out_dir) == ("c", "d", "R")
    assert p.parse_args(["demo", "--out", "D"]).out_dir == p.parse_args(["demo", "--out-dir", "D"]).out_dir == "D"


def test_excitation_writes_a_folder_with_out_dir_and_with_the_old_o_dir(tmp_path, capsys):
    for opt, d in (("--out-dir", tmp_path / "new"), ("-o", tmp_path / "old")):
        assert main(["excitation", opt, str(d), "--profile", "step-y", "-q"]) == 0
        assert (d / "step_y.csv").is_file()
    assert main(["excitation", "--out-dir", str(tmp_path / "x.csv"), "-q"]) == 2  # a file name: -o is for that
    assert "-o FILE" in capsys.readouterr().err
    assert main(["excitation", "-q"]) == 2


def test_design_options_on_an_observer_file_are_refused_with_the_reason(tmp_path, capsys):
    log = _log(tmp_path / "l.csv", volts=(1.0, 1.0))
    obs = tmp_path / "obs.json"
    assert main(["design", "paper", "-o", str(obs), "-q"]) == 0
    for extra in (["--method", "kalman", "--bandwidth", "10"], ["--noise", "0.01"], ["--tau-f", "5e-5"]):
        assert main(["estimate", str(obs), log, "-o", str(tmp_path / "e.csv"), *extra]) == 2
        err = capsys.readouterr().err
        assert "already designed" in err and "piezo-uio design" in err and extra[0] in err
        assert not (tmp_path / "e.csv").exists()
    # with a model (or 'paper') they design now, as before
    assert main(["estimate", "paper", log, "-o", str(tmp_path / "e.csv"), "--method", "kalman", "--bandwidth",
                 "10", "-q"]) == 0


@pytest.mark.parametrize("quiet", [False, True])
def test_each_warning_once_its_file_named_once_and_kept_by_quiet(tmp_path, capsys, calibrated, quiet):
    log = _log(tmp_path / "i_8V.csv")
    assert main(["estimate", calibrated, log, "-o", str(tmp_path / "e.csv"), *(["-q"] if quiet else [])]) == 0
    cap = capsys.readouterr()
    text = cap.out + cap.err
    warnings = [ln for ln in text.splitlines() if ln.startswith(("warning:", "piezo-uio:"))]
    # the model has a calibrated range: that is the check (the fixed +-10 V one does not add a second line)
    assert len(warnings) == 1, text
    assert "outside [-7, 7] V" in warnings[0] and "beyond +-10 V" not in text
    assert warnings[0].count("i_8V.csv") == 1, warnings[0]  # (not "i_8V.csv: i_8V.csv: ...")
    if quiet:
        assert cap.out == "" and warnings[0].startswith("piezo-uio: warning: ")


def test_without_a_calibrated_range_the_drive_range_is_checked_once(tmp_path, capsys):
    log = _log(tmp_path / "hv.csv")
    assert main(["estimate", "paper", log, "-o", str(tmp_path / "e.csv"), "-q"]) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "beyond +-10 V" in ln]
    assert len(lines) == 1 and lines[0].count("hv.csv") == 1, err


def test_identify_needs_pushes_or_a_known_compliance(tmp_path, capsys):
    args = ["identify", "--step-y", "a.csv", "--step-z", "b.csv", "--quasistatic-y", "c.csv", "--quasistatic-z",
            "d.csv", "-o", str(tmp_path / "m.json")]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "--push-y and --push-z" in err and "--compliance" in err


def test_known_compliance_from_numbers_or_a_model_or_observer_file(tmp_path):
    from piezo_uio.errors import PiezoUIOError
    from piezo_uio.identification.compliance import known_compliance
    from piezo_uio.model.loader import load_model

    np.testing.assert_array_equal(known_compliance("1.0,0.05,0.04,1.1"), [[1.0, 0.05], [0.04, 1.1]])
    paper = np.asarray(load_model("paper").compliance)
    load_model("paper").save(str(tmp_path / "m.json"))
    assert main(["design", str(tmp_path / "m.json"), "-o", str(tmp_path / "o.json"), "-q"]) == 0
    np.testing.assert_array_equal(known_compliance(str(tmp_path / "m.json")), paper)
    np.testing.assert_array_equal(known_compliance(str(tmp_path / "o.json")), paper)
    for bad in ("1,2,3", "1,2,x,4", "1,2,nan,4"):
        with pytest.raises(PiezoUIOError, match="--compliance"):
            known_compliance(bad)


def test_design_report_gives_force_noise_in_mN(capsys, tmp_path):
    assert main(["design", "paper", "-o", str(tmp_path / "o.json")]) == 0
    text = capsys.readouterr().out
    assert "uN" not in text and "mN RMS at 5 nm sensor noise" in text.splitlines()[0]
    rep = json.loads((tmp_path / "o.json").read_text())["report"]
    assert f"{rep['expected_force_noise_rms_mN'][0]:.2g}" in text.splitlines()[0]


def test_a_logged_warning_reads_as_one_and_quiet_keeps_it(tmp_path, capsys):
    """simulate / identify read their logs whole: the reader's warning goes through the log, once, as
    'piezo-uio: warning: FILE: ...' with -q too."""
    import subprocess
    import sys

    log = _log(tmp_path / "hv.csv")
    r = subprocess.run([sys.executable, "-m", "piezo_uio", "simulate", "paper", log, "-o", str(tmp_path / "s.csv"),
                        "-q"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout == ""
    err = [ln for ln in r.stderr.splitlines() if ln]
    assert len(err) == 1 and err[0].startswith("piezo-uio: warning: ") and err[0].count("hv.csv") == 1, err


def test_quiet_demo_keeps_the_warnings_of_its_status_lines(capsys):
    from piezo_uio.cli import _warnings_only

    _warnings_only("end-to-end on the lab-like plant:\nverdict: ...\nWARNING: the identified model is not strongly "
                   "detectable\n  table row")
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err == "piezo-uio: warning: the identified model is not strongly detectable\n"
