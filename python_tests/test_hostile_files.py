"""Hostile model and observer files, second round: one validator per file section for every command
(an observer's model section is checked exactly as a model file is), duplicate JSON keys refused
everywhere, nesting capped; each refusal one line naming the file (and the key), the work folder
unchanged."""

from __future__ import annotations

import json

import pytest

import test_hostile as hostile

obs_file, ws = hostile.obs_file, hostile.ws  # the shared fixtures: the paper's observer, the work folder
refused, rd, wr = hostile.refused, hostile.rd, hostile.wr


def _commands(name):
    """Every command that reads a model or observer file."""
    return [["estimate", name, "good.csv", "-o", "e.csv"],
            ["estimate", name, "good.csv", "-o", "e.csv", "--smooth"],
            ["export-header", name, "-o", "e.hpp"],
            ["design", name, "-o", "o.json"],
            ["simulate", name, "good.csv", "-o", "s.csv"]]


def _v2(m):
    m["version"] = 2
    return m


#: a change to a model section -> the key the error names
MODEL_SECTION_CASES = {
    "version 99": (lambda m: m.__setitem__("version", 99), "version"),
    "creep without static gain": (lambda m: _v2(m)["hysteresis"]["yy"].__setitem__(
        "creep", {"time_constants": [1.0], "gains": [-1.0]}), "hysteresis.yy.creep.gains"),
    "misspelt creep": (lambda m: _v2(m)["hysteresis"]["yy"].__setitem__(
        "creeep", {"time_constants": [1.0], "gains": [0.1]}), "hysteresis.yy.creeep"),
    "voltage range a string": (lambda m: _v2(m).__setitem__(
        "voltage_range", {"Uy": "-10..10", "Uz": [-10, 10]}), "voltage_range.Uy"),
    "voltage range one number": (lambda m: _v2(m).__setitem__(
        "voltage_range", {"Uy": [10], "Uz": [-10, 10]}), "voltage_range.Uy"),
    "voltage range a number": (lambda m: _v2(m).__setitem__(
        "voltage_range", {"Uy": 10, "Uz": [-10, 10]}), "voltage_range.Uy"),
}


@pytest.mark.parametrize("case", sorted(MODEL_SECTION_CASES))
@pytest.mark.parametrize("container", ["model file", "observer file"])
def test_a_model_section_is_checked_alike_in_every_file_and_command(ws, capsys, case, container):
    change, key = MODEL_SECTION_CASES[case]
    if container == "model file":
        d = json.loads(rd("model.json"))
        change(d)
    else:
        d = json.loads(rd("obs.json"))
        change(d["model"])
    wr("m.json", json.dumps(d))
    for args in _commands("m.json"):
        if container == "observer file" and args[0] in ("design", "simulate"):
            continue  # (these take a model file: an observer file is refused as such, tested elsewhere)
        refused(ws, args + ["-q"], capsys, "m.json", key)


def _duplicated(text: str, key: str, value: str) -> str:
    """``text`` with ``"key": value`` put again in front of the first ``"key":`` of it."""
    i = text.index(f'"{key}":')
    return text[:i] + f'"{key}": {value}, ' + text[i:]


@pytest.mark.parametrize("file,key,value", [
    ("obs.json", "sample_time", "1e-4"),
    ("obs.json", "method", '"inverse"'),
    ("obs.json", "yy", '{"thresholds": [0.0], "weights": [1.0]}'),  # dynamics.yy (the first "yy") twice
    ("model.json", "sample_time", "1e-4"),
    ("model.json", "compliance", "[[1, 0], [0, 1]]"),
    ("model.json", "format", '"piezo_uio.model"'),  # even the same value twice: the file is ambiguous
])
def test_duplicate_json_keys_are_refused_everywhere(ws, capsys, file, key, value):
    wr("d.json", _duplicated(rd(file), key, value))
    for args in _commands("d.json"):
        if file == "obs.json" and args[0] in ("design", "simulate"):
            continue
        refused(ws, args + ["-q"], capsys, "d.json", key, "twice")


def test_duplicate_hysteresis_entries_are_refused(ws, capsys):
    m = rd("model.json")
    i = m.index('"hysteresis":')
    j = m.index('"yy":', i)
    wr("d.json", m[:j] + '"yy": {"thresholds": [0.0], "weights": [1.0]}, ' + m[j:])
    refused(ws, ["design", "d.json", "-o", "o.json"], capsys, "d.json", "yy", "twice")


def test_json_nesting_is_capped_naming_the_file(ws, capsys):
    d = json.loads(rd("obs.json"))
    deep = {}
    level = deep
    for _ in range(300):  # within what the parser holds, beyond what any file of the tool needs
        level["a"] = {}
        level = level["a"]
    d["gains"]["extra"] = deep
    wr("deep.json", json.dumps(d))
    refused(ws, ["estimate", "deep.json", "good.csv", "-o", "e.csv"], capsys, "deep.json", "nested")
    refused(ws, ["export-header", "deep.json", "-o", "e.hpp"], capsys, "deep.json", "nested")


@pytest.mark.parametrize("ts", [5e-324, 1e-4, 1e300])
def test_an_observer_whose_model_has_another_sample_time_is_refused(ws, capsys, ts):
    # the runtime matrices are of the observer's sample time; the smoother redesigns from the model's
    d = json.loads(rd("obs.json"))
    d["model"]["sample_time"] = ts
    wr("t.json", json.dumps(d))
    for args in _commands("t.json"):
        if args[0] not in ("design", "simulate"):
            refused(ws, args + ["-q"], capsys, "t.json", "sample_time", "differs")


@pytest.mark.parametrize("compliance", [1e-300, 5e-324])
def test_a_smoother_that_overflows_on_the_model_is_one_line_naming_the_file(ws, capsys, compliance):
    d = json.loads(rd("obs.json"))
    d["model"]["compliance"] = [[compliance, 0.0], [0.0, compliance]]
    wr("c.json", json.dumps(d))
    refused(ws, ["estimate", "c.json", "good.csv", "-o", "e.csv", "--smooth", "-q"], capsys, "c.json")
