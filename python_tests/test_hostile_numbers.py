"""Hostile numbers, second round: model values whose products overflow are refused at load (naming the
file and the key), the plant simulator holds an input beyond the input limit as the observers do and
never writes inf or NaN rows, the figures of a summary are computed without overflow."""

from __future__ import annotations

import json

import numpy as np
import pytest

import test_hostile as hostile
from piezo_uio.errors import ModelError
from piezo_uio.model.model import Model

obs_file, ws = hostile.obs_file, hostile.ws  # the shared fixtures: the paper's observer, the work folder
refused, run, rd, wr = hostile.refused, hostile.run, hostile.rd, hostile.wr
log_arrays, write_csv = hostile.log_arrays, hostile.write_csv


def _v2(m):
    m["version"] = 2
    return m


def _set_yy(m, entry):
    _v2(m)["hysteresis"]["yy"] = entry


#: a change to the model -> the key the error names (each one a model that would end in inf or NaN)
OVERFLOWING_MODELS = {
    "a weight near 1e308": (lambda m: m["hysteresis"]["yy"]["weights"].__setitem__(0, 1e308), "hysteresis.yy"),
    "weights of 1e96": (lambda m: m["hysteresis"]["zz"].__setitem__("weights", [1e96] * 15), "hysteresis.zz"),
    "a threshold near 1e308": (lambda m: m["hysteresis"]["yy"]["thresholds"].__setitem__(14, 1e308),
                               "hysteresis.yy.thresholds[14]"),
    "preisach edges near 1e308": (lambda m: _set_yy(m, {"kind": "preisach", "edges": [-1e308, 0, 1e308],
                                                        "weights": [1, 1, 1]}), "hysteresis.yy.edges[0]"),
    "everett edges near 1e308": (lambda m: _set_yy(m, {"kind": "everett", "edges": [-10, 0, 1e308],
                                                       "weights": [1, 1, 1]}), "hysteresis.yy.edges[2]"),
    "everett cells of 1e-300 V": (lambda m: _set_yy(m, {"kind": "everett", "edges": [0, 1e-300, 2e-300],
                                                        "weights": [1, 1, 1]}), "hysteresis.yy.edges[1]"),
    "a linear term near 1e308": (lambda m: _set_yy(m, {"kind": "everett", "edges": [-10, 0, 10],
                                                       "weights": [1, 1, 1], "linear": 1e308}), "hysteresis.yy"),
    "an api polynomial of 1e90": (lambda m: _set_yy(m, {"kind": "api", "thresholds": [0.0], "weights": [1.0],
                                                        "poly": [0.0, 0.0, 1e90]}), "hysteresis.yy"),
    "creep gains near 1e308": (lambda m: _v2(m)["hysteresis"]["yy"].__setitem__(
        "creep", {"time_constants": [1.0], "gains": [1e308]}), "hysteresis.yy"),
    "a creep time constant of 1e-320 s": (lambda m: _v2(m)["hysteresis"]["yy"].__setitem__(
        "creep", {"time_constants": [1e-320], "gains": [0.1]}), "hysteresis.yy.creep.time_constants[0]"),
    "a DC gain that scales the weights beyond": (
        lambda m: m["dynamics"]["yy"].__setitem__("num", [v * 1e98 for v in m["dynamics"]["yy"]["num"]]),
        "hysteresis.yy"),
}


@pytest.mark.parametrize("case", sorted(OVERFLOWING_MODELS))
def test_model_values_whose_products_overflow_are_refused_at_load(ws, capsys, case):
    change, key = OVERFLOWING_MODELS[case]
    m = json.loads(rd("model.json"))
    change(m)
    wr("m.json", json.dumps(m))
    refused(ws, ["simulate", "m.json", "good.csv", "-o", "s.csv"], capsys, "m.json", key)
    refused(ws, ["design", "m.json", "-o", "o.json"], capsys, "m.json", key)
    refused(ws, ["estimate", "m.json", "good.csv", "-o", "e.csv"], capsys, "m.json", key)
    o = json.loads(rd("obs.json"))  # the same model section in an observer file
    o["model"] = m
    wr("o.json", json.dumps(o))
    refused(ws, ["estimate", "o.json", "good.csv", "-o", "e.csv"], capsys, "o.json", key)
    refused(ws, ["export-header", "o.json", "-o", "e.hpp", "--scalar", "double"], capsys, "o.json", key)


def test_a_plausible_extreme_model_still_loads(ws):
    m = json.loads(rd("model.json"))
    m["hysteresis"]["yy"]["weights"] = [1e3] * 15  # 15 mm/V: absurd for a piezo, but computable
    Model.from_dict(m, source="m.json")
    _v2(m)["hysteresis"]["zz"]["creep"] = {"time_constants": [1e-6, 1e6], "gains": [10.0, -0.5]}
    Model.from_dict(m, source="m.json")


@pytest.mark.parametrize("col,value", [(1, 1e308), (2, -1e308), (1, 2e6), (5, 1e308)])
def test_simulate_holds_an_input_beyond_the_limit_and_says_so(ws, capsys, col, value):
    a = log_arrays(force=True)
    a[100, col] = value
    write_csv("big.csv", a, names="t,Uy,Uz,y,z,Fy,Fz")
    rc, _out, err = run(["simulate", "paper", "big.csv", "-o", "s.csv", "-q"], capsys)
    assert rc == 0, err
    out = np.genfromtxt("s.csv", delimiter=",", names=True)
    assert np.all(np.isfinite(out["y"])) and np.all(np.isfinite(out["z"]))
    assert "held" in err and "big.csv" in err
    assert np.max(np.abs(out["y"])) < 100.0  # the paper's stroke, not an overflow


def test_plant_simulate_never_returns_non_finite_rows_nor_changes_its_input():
    from piezo_uio.model.loader import load_model
    from piezo_uio.runtime.plant import Plant

    model = load_model("paper")
    U = np.zeros((50, 2))
    U[10, 0] = 1e308
    keep = U.copy()
    delta = Plant(model).simulate(U)
    assert np.all(np.isfinite(delta))
    assert np.array_equal(U, keep, equal_nan=True)
    with pytest.raises(ModelError):
        Model.from_dict(dict(model.to_dict(), hysteresis={
            k: {"thresholds": [0.0], "weights": [1e308]} for k in ("yy", "yz", "zy", "zz")}))


def _spiked_log(path):
    """good.csv with reference forces, 4 displacements beyond the input limit and one reference force
    of 1e308 mN."""
    a = log_arrays(force=True)
    a[100:104, 3] = 2e6
    a[200, 5] = 1e308
    write_csv(path, a, names="t,Uy,Uz,y,z,Fy,Fz")


@pytest.mark.parametrize("smooth", [[], ["--smooth"]])
@pytest.mark.parametrize("out", ["e.csv", "e.npy"])
def test_invalid_samples_counted_as_flagged_and_rms_computed_scaled(ws, capsys, smooth, out):
    _spiked_log("big.csv")
    rc, _o, err = run(["estimate", "obs.json", "big.csv", "-o", out, "--summary", "s.json", "-q"] + smooth, capsys)
    assert rc == 0, err
    s = json.loads(rd("s.json"))
    assert s["invalid_samples"] == 4
    fy = s["errors"]["Fy"]
    assert fy["max_error_mN"] == pytest.approx(1e308)
    assert fy["rms_error_mN"] == pytest.approx(1e308 / np.sqrt(fy["samples"]), rel=1e-9)  # (not null)
    assert s["errors"]["Fz"]["rms_error_mN"] < 10.0
    # -q: errors and warnings only: both warnings on stderr, naming the log
    lines = err.strip().split("\n")
    assert any("4 finite sample(s) treated as invalid" in x and "big.csv" in x for x in lines), err
    assert any("sum of squares of the Fy errors" in x for x in lines), err


def test_the_console_line_never_prints_a_300_digit_number(ws, capsys):
    _spiked_log("big.csv")
    rc, out, err = run(["estimate", "obs.json", "big.csv", "-o", "e.csv"], capsys)
    assert rc == 0, err
    line = [x for x in out.split("\n") if x.startswith("big.csv:")][0]
    assert "1e+308" in line and len(line) < 200, line


def test_error_accumulator_matches_a_scaled_reference():
    from piezo_uio.pipeline.summary import ErrorAccumulator

    rng = np.random.default_rng(0)
    F = rng.normal(size=(1000, 2))
    F_hat = F + rng.normal(size=(1000, 2))
    F[7, 0] = 3e200
    acc = ErrorAccumulator()
    for k in range(0, 1000, 300):
        acc.add(F[k:k + 300], F_hat[k:k + 300], np.ones(len(F[k:k + 300]), bool))
    e = (F_hat - F) / 3e200
    res = acc.result()
    assert res["Fy"]["rms_error_mN"] == pytest.approx(3e200 * np.sqrt(np.mean(e[:, 0] ** 2)), rel=1e-12)
    assert res["Fz"]["rms_error_mN"] == pytest.approx(np.sqrt(np.mean((F_hat[:, 1] - F[:, 1]) ** 2)), rel=1e-12)
    assert len(acc.warnings()) == 1


@pytest.mark.parametrize("command", [["design", "m.json", "-o", "o.json"],
                                     ["estimate", "m.json", "good.csv", "-o", "e.csv"],
                                     ["export-header", "m.json", "-o", "h.hpp"]])
def test_a_tiny_compliance_is_one_line_not_a_raw_warning(ws, capsys, command):
    m = json.loads(rd("model.json"))
    m["compliance"] = [[1e-300, 0.0], [0.0, 1e-300]]
    wr("m.json", json.dumps(m))
    refused(ws, command, capsys, "m.json")


def test_a_header_value_beyond_float_names_the_file(ws, capsys):
    m = json.loads(rd("model.json"))
    m["compliance"] = [[1e300, 0.0], [0.0, 1e300]]
    wr("m.json", json.dumps(m))
    refused(ws, ["export-header", "m.json", "-o", "h.hpp"], capsys, "m.json", "single precision")


@pytest.mark.parametrize("smooth", [[], ["--smooth"]])
@pytest.mark.parametrize("quiet", [[], ["-q"]])
def test_a_warning_names_the_log_once_and_stderr_says_it_once(ws, smooth, quiet):
    import subprocess

    a = log_arrays()
    a[100, 3] = 1e7  # y beyond the input limit (and an implausible magnitude in um: the reader's warning)
    a[300, 4] = np.nan
    write_csv("bad.csv", a)
    res = subprocess.run(hostile.CLI + ["estimate", "obs.json", "bad.csv", "-o", "e.csv"] + smooth + quiet,
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    text = res.stdout + res.stderr
    assert "bad.csv: bad.csv:" not in text and "Traceback" not in text
    # the reader's warning on y said once: with the console lines, or with -q on stderr (the log's z is also
    # implausibly small for the model's displacement range: a second warning, on z)
    lines = [ln for ln in text.splitlines() if "column y" in ln and "implausible" in ln]
    assert len(lines) == 1, text
    if quiet:
        assert "implausible" in res.stderr and "implausible" not in res.stdout
    assert sum("treated as invalid" in ln for ln in text.splitlines()) == 1, text
