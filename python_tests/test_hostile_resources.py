"""Hostile model and observer files, resources: a file is refused by its size or by the sizes it declares
(transfer order, hysterons, grid cells, arrays and strings) before its lists are converted, and a file
within every bound is processed (design, estimate, export-header) and never written larger than the tool
reads back. Behaviour only: the memory these keep bounded is measured by tools/bench_hostile.py, not here
(the machine is shared)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import test_hostile as hostile
from piezo_uio.limits import (
    JSON_MAX_BYTES,
    JSON_MAX_CONTAINERS,
    JSON_MAX_STRINGS,
    MAX_CELLS,
    MAX_HYSTERONS,
    MAX_TRANSFER_ORDER,
)

obs_file, ws = hostile.obs_file, hostile.ws  # the shared fixtures: the paper's observer, the work folder
refused, run, rd, wr = hostile.refused, hostile.run, hostile.rd, hostile.wr


def _commands(name):
    """Every command that reads a model or observer file (as test_hostile_files)."""
    return [["estimate", name, "good.csv", "-o", "e.csv"],
            ["export-header", name, "-o", "e.hpp"],
            ["design", name, "-o", "o.json"],
            ["simulate", name, "good.csv", "-o", "s.csv"]]


def _grid_text(cells: int, kind: str = "everett") -> str:
    """A hysteresis entry of ``cells`` cells as JSON text, weights 0 but the first (the shortest text)."""
    n = cells * (cells + 1) // 2
    edges = json.dumps(np.linspace(-10.0, 10.0, cells + 1).tolist())
    return f'{{"kind": "{kind}", "edges": {edges}, "weights": [1' + ",0" * (n - 1) + "]}"


def _with_entry(model: dict, key: str, entry_text: str) -> str:
    """The model file text with hysteresis.``key`` replaced by ``entry_text`` (version 2)."""
    model = dict(model, version=2)
    model["hysteresis"] = dict(model["hysteresis"], **{key: "@@"})
    return json.dumps(model).replace('"@@"', entry_text)


def _as_observer(model_text: str) -> str:
    obs = json.loads(rd("obs.json"))
    obs["model"] = "@@"
    return json.dumps(obs).replace('"@@"', model_text)


def test_a_34_mib_grid_of_6000_cells_is_refused_by_its_size_in_every_command(ws, capsys):
    # the case of the issue: a version 2 model of 6000 cells (18 M weights, 34 MiB) ran design beyond 2 GB
    model = json.loads(rd("model.json"))
    text = _with_entry(model, "yy", _grid_text(6000))
    assert len(text) > JSON_MAX_BYTES
    wr("big.json", text)
    wr("bigobs.json", _as_observer(text))
    for args in _commands("big.json"):
        if args[0] in ("estimate", "export-header"):
            args = [a.replace("big.json", "bigobs.json") for a in args]
        refused(ws, args + ["-q"], capsys, "big.json" if args[0] in ("design", "simulate") else "bigobs.json",
                "MiB")


@pytest.mark.parametrize("case", ["cells", "hysterons", "order", "order num"])
@pytest.mark.parametrize("container", ["model file", "observer file"])
def test_operator_sizes_are_bounded_in_every_command(ws, capsys, case, container):
    model = json.loads(rd("model.json"))
    if case == "cells":  # a small file (weights 0): refused by the cells it declares, not by its size
        text, key = _with_entry(model, "zz", _grid_text(MAX_CELLS + 1)), "hysteresis.zz.edges"
    elif case == "hysterons":
        n = MAX_HYSTERONS + 1
        entry = json.dumps({"kind": "pi", "thresholds": list(range(n)), "weights": [1e-4] * n})
        text, key = _with_entry(model, "yy", entry), "hysteresis.yy.thresholds"
    else:
        part = "den" if case == "order" else "num"
        model["dynamics"]["yz"][part] = [1.0] * (MAX_TRANSFER_ORDER + 2)
        text, key = json.dumps(model), f"dynamics.yz.{part}"
    assert len(text) < JSON_MAX_BYTES
    wr("m.json", text if container == "model file" else _as_observer(text))
    for args in _commands("m.json"):
        if container == "observer file" and args[0] in ("design", "simulate"):
            continue  # (these take a model file)
        refused(ws, args + ["-q"], capsys, "m.json", key, "at most")


@pytest.mark.parametrize("what,item,count", [("arrays", "[]", JSON_MAX_CONTAINERS),
                                              ("strings", '"ab"', JSON_MAX_STRINGS)])
def test_json_arrays_and_strings_are_counted_before_parsing(ws, capsys, what, item, count):
    # each parsed array or string costs ~60 bytes whatever its text: 16 MiB of "[]," would be ~0.4 GB
    for name in ("model.json", "obs.json"):
        d = json.loads(rd(name))
        d["notes"] = "@@"
        wr("n.json", json.dumps(d).replace('"@@"', "[" + ",".join([item] * (count + 1)) + "]"))
        for args in _commands("n.json"):
            if name == "obs.json" and args[0] in ("design", "simulate"):
                continue
            refused(ws, args + ["-q"], capsys, "n.json", f"more than {count} {what}")


def test_design_never_writes_an_observer_file_larger_than_it_reads(ws, capsys, monkeypatch):
    import piezo_uio.files.jsonfile as jf

    def compact(d):
        return len(json.dumps(d, separators=(",", ":")))

    model = json.loads(rd("model.json"))
    extra = compact(json.loads(rd("obs.json"))) - compact(model)  # what an observer adds to its model
    notes = list(range(10_000, 15_000))
    cap = compact(model) + compact(notes) + extra + 5000  # (the cap scaled down: the same code path)
    monkeypatch.setattr(jf, "JSON_MAX_BYTES", cap)
    monkeypatch.setattr(jf, "INDENT_MAX_BYTES", 1000)
    # an observer over the indentation bound: written without indentation, and read back
    model["notes"] = notes
    wr("m1.json", json.dumps(model))
    rc, _out, err = run(["design", "m1.json", "-o", "o1.json", "-q"], capsys)
    assert rc == 0, err
    assert os.path.getsize("o1.json") < cap
    assert b"\n" not in rd("o1.json", "rb").rstrip(b"\n")  # (no indentation: one line)
    rc, _out, err = run(["estimate", "o1.json", "good.csv", "-o", "e.csv", "-q"], capsys)
    assert rc == 0, err
    # a model within the cap whose observer is not: refused before anything is written
    model["notes"] = notes + list(range(2000))
    wr("m2.json", json.dumps(model))
    assert os.path.getsize("m2.json") < cap
    refused(ws, ["design", "m2.json", "-o", "o2.json", "-q"], capsys, "o2.json", "MiB")


def test_export_header_refuses_a_header_over_its_cap_before_writing(ws, capsys, monkeypatch):
    import piezo_uio.export.header as header

    monkeypatch.setattr(header, "HEADER_MAX_BYTES", 10_000)  # (the paper's header is ~40 kB)
    refused(ws, ["export-header", "obs.json", "-o", "e.hpp", "-q"], capsys, "obs.json", "header", "MiB")


@pytest.mark.slow
def test_four_grids_at_the_cell_bound_are_designed_estimated_and_exported(ws, capsys):
    # the largest operators a model may have, in full precision (about 11 MB of JSON): every command
    # processes them (tools/bench_hostile.py: peak RSS about 120 MB each)
    model = json.loads(rd("model.json"))
    model["version"] = 2
    rng = np.random.default_rng(7)
    n = MAX_CELLS * (MAX_CELLS + 1) // 2
    for k in model["hysteresis"]:
        sign = -1.0 if k in ("yz", "zy") else 1.0
        model["hysteresis"][k] = {"kind": "everett", "edges": np.linspace(-10, 10, MAX_CELLS + 1).tolist(),
                                  "weights": (sign * rng.uniform(0, 14.0 / n, n)).tolist(), "linear": 0.1 * sign,
                                  "creep": {"time_constants": [0.01, 1.0], "gains": [0.02, 0.01]}}
    wr("grid.json", json.dumps(model, separators=(",", ":")))
    for args in (["design", "grid.json", "-o", "o.json"], ["estimate", "o.json", "good.csv", "-o", "e.csv"],
                 ["export-header", "o.json", "-o", "e.hpp", "--scalar", "double"]):
        rc, _out, err = run(args + ["-q"], capsys)
        assert rc == 0, (args, err)
    assert os.path.getsize("o.json") < JSON_MAX_BYTES
    hostile.no_temp_files(ws)


def test_long_integers_are_refused_and_long_digit_strings_kept(ws, capsys):
    # integers are checked one by one only when the text has a run of digits that long: the same answers
    model = json.loads(rd("model.json"))
    model["serial"] = "7" * 150  # (a string of digits: no number)
    wr("s.json", json.dumps(model))
    rc, _out, err = run(["design", "s.json", "-o", "o.json", "-q"], capsys)
    assert rc == 0, err
    assert json.loads(rd("o.json"))["model"]["serial"] == "7" * 150
    wr("i.json", json.dumps(model).replace('"' + "7" * 150 + '"', "7" * 101))
    refused(ws, ["design", "i.json", "-o", "o2.json", "-q"], capsys, "i.json", "101 digits")
