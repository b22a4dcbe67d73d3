"""Hostile excitation parameters: bounded by the size of the profile they imply (refused before anything
is allocated), and no degenerate profile (one that identify would refuse) is written; each refusal is
one line naming the option, nothing is written."""

from __future__ import annotations

import json
import os
import resource

import pytest

import test_hostile as hostile
from piezo_uio.identification.excitation import profiles

refused, run = hostile.refused, hostile.run


@pytest.fixture
def here(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.mark.parametrize("args,says", [
    (["--sample-time", "1e-9"], "samples"),
    (["--hold", "3600"], "--hold"),
    (["--frequency", "1e-6"], "samples"),
    (["--frequency", "1e-9"], "samples"),
    (["--periods", "1000"], "--periods"),
    (["--sample-time", "1"], "--sample-time"),
    (["--sample-time", "0.05", "--profile", "step-y"], "before the step"),
    (["--sample-time", "0.2", "--profile", "push-y"], "--sample-time"),
    (["--amplitude", "1e-13"], "--amplitude"),
    (["--step", "1e-13", "--profile", "step-z"], "--step"),
    (["--step", "0", "--profile", "step-z"], "step"),
    (["--hold", "0", "--amplitude", "0.5"], "--hold 0"),  # (the decaying sine alone peaks below 0.5 V)
    (["--hold", "0", "--amplitude", "0.6", "--periods", "1", "--sample-time", "1e-3"], "--amplitude"),
])
def test_excitation_parameters_are_bounded_before_allocating(here, capsys, args, says):
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (min(hard, 3 << 30) if hard > 0 else 3 << 30, hard))
    try:  # (under 3 GB of address space: a profile of 1e10 samples would be "out of memory", not refused)
        refused(here, ["excitation", "-o", "exc"] + args + ["-q"], capsys, says)
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
    assert not os.path.exists("exc")


def test_the_default_profiles_pass_and_the_cap_is_what_it_says():
    from piezo_uio.identification.excitation import MAX_PROFILE_SAMPLES

    table = profiles()
    assert all(U.shape[0] < MAX_PROFILE_SAMPLES for U, _F, _c in table.values())
    with pytest.raises(Exception, match="more than"):
        profiles(hold=MAX_PROFILE_SAMPLES * 5e-5 / 4 + 1.0)


#: parameter sets at the edges excitation accepts (the issue's --frequency 2 among them); at the default
#: sample time the profiles are ~1 M samples (tens of seconds each here): those beyond the issue's case
#: run with --full, and at a coarse sample time in the quick tier
_COARSE = ["--sample-time", "1e-3"]
_EDGES = [["--amplitude", "0.5"], ["--step", "-0.5"], ["--step", "1000"], ["--hold", "0"]]
ACCEPTED = ([["--frequency", "2"], ["--frequency", "2", "--periods", "1", "--hold", "0"], _COARSE,
             _COARSE + ["--frequency", "2", "--amplitude", "1000"], _COARSE + ["--frequency", "0.01", "--periods", "1"]]
            + [_COARSE + a for a in _EDGES] + [_COARSE + ["--hold", "0", "--amplitude", "0.7", "--periods", "1"]]
            + [pytest.param(a, marks=pytest.mark.slow) for a in [[]] + _EDGES])


@pytest.mark.parametrize("args", ACCEPTED, ids=lambda a: " ".join(a) or "defaults")
def test_every_profile_excitation_writes_passes_identify_checks(here, capsys, args):
    # excitation -> the paper's plant (simulate, as an experiment would give the displacements) ->
    # identify's checks of the six calibration logs (identification.checks.check_logs)
    from piezo_uio.identification.checks import LOG_NAMES, check_logs
    from piezo_uio.logs import read_log
    from piezo_uio.model.loader import load_model

    rc, _out, err = run(["excitation", "-o", "exc", "-q"] + args, capsys)
    assert rc == 0, err
    model = load_model("paper").to_dict()  # (continuous-time D: sampled at the profile's sample time)
    if "--sample-time" in args:
        model["sample_time"] = float(args[args.index("--sample-time") + 1])
    with open("m.json", "w") as f:
        json.dump(model, f)
    files = {"step_y": "step_y", "step_z": "step_z", "sine_y": "quasistatic_y", "sine_z": "quasistatic_z",
             "push_y": "push_y", "push_z": "push_z"}
    chunks = {}
    for k in LOG_NAMES:
        rc, _out, err = run(["simulate", "m.json", f"exc/{files[k]}.csv", "-o", f"{k}.csv", "-q"], capsys)
        assert rc == 0, err
        chunks[k] = read_log(f"{k}.csv")
    check_logs(chunks, {k: f"{k}.csv" for k in LOG_NAMES})


def test_a_coarse_2_hz_profile_passes_the_hysteresis_fit_inputs(here):
    # the fit's own input checks (turning points, samples away from the steps) on the coarsest fast case
    from piezo_uio.identification.hysteresis_fit import fit_hysteresis
    from piezo_uio.model.loader import load_model
    from piezo_uio.runtime.plant import Plant

    U, _F, _c = profiles(sample_time=1e-3, frequency=2.0, amplitude=1000.0)["quasistatic_y"]
    y = Plant(load_model("paper")).simulate(U)[:, 0]
    fit = fit_hysteresis(U[:, 0], y, 1e-3, classes=("pi",))
    assert fit is not None


def test_excitation_to_standard_output_writes_one_csv_profile_and_creates_nothing(here, capsys):
    rc, out, err = run(["excitation", "-o", "-", "--profile", "step-z"], capsys)
    assert rc == 0, err
    lines = out.splitlines()
    assert lines[0] == "# piezo_uio excitation: step_z" and "t,Uy,Uz" in lines[:4]
    assert "excitation: -" in err  # (the status line on stderr: stdout holds the profile only)
    assert os.listdir(here) == []


@pytest.mark.parametrize("name", ["a.csv/", "p.npy/", "x.mat//"])
def test_excitation_refuses_a_folder_named_like_a_file(here, capsys, name):
    refused(here, ["excitation", "-o", name, "-q"], capsys, name.rstrip("/"), "folder")
    assert os.listdir(here) == []
