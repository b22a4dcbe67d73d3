"""Hostile export-header cases, second round: a header is written only if it configures in its own
scalar type (the checks of the C++ configure, run by the exporter on the rounded values), never with
``inf`` literals; the refusal names the file and the key, and nothing is written."""

from __future__ import annotations

import json
import re

import pytest

import test_hostile as hostile

obs_file, ws = hostile.obs_file, hostile.ws  # the shared fixtures: the paper's observer, the work folder
refused, run, rd, wr = hostile.refused, hostile.run, hostile.rd, hostile.wr


def _v2(m):
    m["version"] = 2
    return m


def _fine_grid(kind):
    return lambda m: _v2(m)["hysteresis"].__setitem__(
        "yy", {"kind": kind, "edges": [-10.0, 1.0, 1.0 + 1e-9, 10.0], "weights": [1.0] * 6})


#: a model change -> the key named; each one exports in double, not in float
FLOAT_REFUSES = {
    "creep time constant 1e308": (lambda m: _v2(m)["hysteresis"]["yy"].__setitem__(
        "creep", {"time_constants": [1e308], "gains": [0.1]}), "hysteresis.yy.creep.time_constants[0]"),
    "thresholds below float resolution": (
        lambda m: m["hysteresis"]["zy"]["thresholds"].__setitem__(2, m["hysteresis"]["zy"]["thresholds"][1] + 1e-9),
        "hysteresis.zy.thresholds[2]"),
    "everett edges below float resolution": (_fine_grid("everett"), "hysteresis.yy.edges[2]"),
    "preisach edges below float resolution": (_fine_grid("preisach"), "hysteresis.yy.edges[2]"),
    "a weight beyond float range": (lambda m: m["hysteresis"]["yy"]["weights"].__setitem__(3, 1e40),
                                    "hysteresis.yy.weights[3]"),
}


@pytest.mark.parametrize("case", sorted(FLOAT_REFUSES))
@pytest.mark.parametrize("container", ["model file", "observer file"])
def test_a_header_is_exported_only_if_it_configures_in_its_scalar(ws, capsys, case, container):
    change, key = FLOAT_REFUSES[case]
    m = json.loads(rd("model.json"))
    change(m)
    if container == "observer file":
        o = json.loads(rd("obs.json"))
        o["model"] = m
        m = o
    wr("m.json", json.dumps(m))
    refused(ws, ["export-header", "m.json", "-o", "h.hpp"], capsys, "m.json", key, "float")
    rc, _out, err = run(["export-header", "m.json", "-o", "h.hpp", "--scalar", "double", "-q"], capsys)
    assert rc == 0, err
    assert not re.search(r"[-+ {,]inf|nan", rd("h.hpp")), "a non-finite literal in the header"


def test_no_inf_literal_in_a_double_header():
    from piezo_uio.errors import PiezoUIOError
    from piezo_uio.export.header import _literal

    for v in (float("inf"), -float("inf"), float("nan")):
        with pytest.raises(PiezoUIOError):
            _literal(v, "double")
    assert _literal(1.0, "double") == "1.0"
