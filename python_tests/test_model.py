"""Tests of the model dataclasses and the model file (piezo_uio.model.model)."""

from __future__ import annotations

import copy
import json
import logging
import math
import os
import re

import numpy as np
import pytest

from piezo_uio.errors import ModelError
from piezo_uio.model.conventions import input_index
from piezo_uio.model.loader import load_model
from piezo_uio.model.model import TRANSFERS, UNITS, Model, Transfer
from piezo_uio.model.paper import paper_dict, paper_model


def good_dict() -> dict:
    """A small valid model file (D already normalised), with an extra key."""
    return {
        "format": "piezo_uio.model",
        "version": 1,
        "sample_time": 5e-05,
        "units": dict(UNITS),
        "dynamics": {
            "yy": {"num": [2000.0], "den": [1.0, 2000.0]},
            "yz": {"num": [500.0], "den": [1.0, 500.0]},
            "zy": {"num": [10.0, 9e6], "den": [1.0, 300.0, 9e6]},
            "zz": {"num": [1.5e9], "den": [1.0, 700.0, 6.25e6, 1.5e9]},
        },
        "compliance": [[0.8, 0.03], [0.02, 1.0]],
        "hysteresis": {
            "yy": {"thresholds": [0.0, 1.0, 2.0], "weights": [3.0, 0.5, 0.25]},
            "yz": {"thresholds": [0.0], "weights": [-0.2]},
            "zy": {"thresholds": [0.0, 3.0], "weights": [-0.05, -0.001]},
            "zz": {"thresholds": [0.0, 1.5], "weights": [2.5, 0.4]},
        },
        "calibration": {"operator": "x", "logs": ["a.csv", "b.csv"], "date": "2024-01-01"},
    }


def write(tmp_path, d, name="bad.json"):
    p = tmp_path / name
    p.write_text(json.dumps(d))  # NaN / Infinity are written as JSON's NaN / Infinity literals
    return p


# ----------------------------------------------------------------------------------------------
# round trip and basics
# ----------------------------------------------------------------------------------------------


def test_round_trip_keeps_extra_keys(tmp_path):
    m = Model.from_dict(good_dict(), source="good")
    assert "normalisation" not in m.metadata
    assert m.metadata == {"calibration": good_dict()["calibration"]}
    p = tmp_path / "m.json"
    m.save(p)
    back = Model.load(p)
    assert back == m
    assert back.metadata["calibration"] == good_dict()["calibration"]
    assert back.name == "m"
    on_disk = json.loads(p.read_text())
    assert on_disk["calibration"] == good_dict()["calibration"]
    assert list(on_disk)[:2] == ["format", "version"]
    # floats survive exactly (json writes repr)
    assert back.hysteresis["yy"].weights.tolist() == [3.0, 0.5, 0.25]


def test_round_trip_of_the_paper_model(tmp_path):
    m = paper_model()
    p = tmp_path / "paper.json"
    m.save(p)
    back = load_model(p)
    assert back == m
    # the saved file is normalised: no new note; the cross PIs are negative as a whole and accepted
    assert "normalisation" not in back.metadata
    assert np.all(back.hysteresis["yz"].weights < 0) and np.all(back.hysteresis["zy"].weights < 0)
    assert back.metadata["eq5_reconstructed"] is True


def test_equality_detects_differences():
    a = Model.from_dict(good_dict())
    d = good_dict()
    d["compliance"][0][1] = 0.031
    assert a != Model.from_dict(d)
    d = good_dict()
    d["calibration"]["operator"] = "y"
    assert a != Model.from_dict(d)


def test_load_model_paper():
    m = load_model("paper")
    assert isinstance(m, Model) and m.name == "paper"
    assert m.metadata["eq5_reconstructed"] is True
    assert set(m.metadata["normalisation"]) == set(TRANSFERS)
    assert load_model(m) is m
    assert m.order == 12


def test_force_input_matrix_and_indices():
    m = Model.from_dict(good_dict())
    assert m.force_input_matrix.tolist() == [[-0.8, 0.0], [0.0, -0.03], [-0.02, 0.0], [0.0, -1.0]]
    assert [input_index(k) for k in TRANSFERS] == [0, 1, 0, 1]
    with pytest.raises(ModelError, match="unknown transfer key 'xy'"):
        input_index("xy")


def test_arrays_are_read_only():
    m = Model.from_dict(good_dict())
    with pytest.raises(ValueError):
        m.dynamics["yy"].num[0] = 1.0
    with pytest.raises(ValueError):
        m.hysteresis["yy"].weights[0] = 1.0
    with pytest.raises(ValueError):
        m.compliance[0, 0] = 1.0


def test_leading_zeros_of_num_are_dropped():
    d = good_dict()
    d["dynamics"]["yy"]["num"] = [0.0, 2000.0]
    m = Model.from_dict(d)
    assert m.dynamics["yy"].num.tolist() == [2000.0]


# ----------------------------------------------------------------------------------------------
# normalisation
# ----------------------------------------------------------------------------------------------


def test_normalisation_folds_gain_into_pi(caplog):
    d = good_dict()
    d["dynamics"]["yy"]["num"] = [11040.0]  # DC gain 5.52
    d["dynamics"]["zy"]["num"] = [10.0, -0.0713 * 9e6]  # negative DC gain -0.0713
    d["hysteresis"]["zy"]["weights"] = [0.05, 0.001]  # written with unit sign: folding flips it
    with caplog.at_level(logging.INFO, logger="piezo_uio.model"):
        m = Model.from_dict(d, source="gain.json")
    note = m.metadata["normalisation"]
    assert set(note) == {"yy", "zy"}
    assert note["yy"] == 11040.0 / 2000.0
    assert note["zy"] == pytest.approx(-0.0713, rel=1e-12)  # rel: one division
    assert m.dynamics["yy"].dc_gain == pytest.approx(1.0, rel=1e-15, abs=0)
    assert m.dynamics["zy"].dc_gain == pytest.approx(1.0, rel=1e-15, abs=0)
    assert m.hysteresis["yy"].weights.tolist() == (np.array([3.0, 0.5, 0.25]) * note["yy"]).tolist()
    assert np.all(m.hysteresis["zy"].weights < 0)
    assert m.dynamics["zy"].den.tolist() == [1.0, 300.0, 9e6]
    msgs = [r.getMessage() for r in caplog.records]
    assert any("gain.json: dynamics.yy: DC gain 5.52" in s for s in msgs)
    assert any("dynamics.zy" in s for s in msgs)
    assert m.normalisation == note


def test_normalisation_note_is_not_saved(tmp_path):
    d = good_dict()
    d["dynamics"]["yy"]["num"] = [4000.0]
    m = Model.from_dict(d)
    assert m.metadata["normalisation"] == {"yy": 2.0}
    p = tmp_path / "n.json"
    m.save(p)
    assert "normalisation" not in json.loads(p.read_text())
    back = Model.load(p)
    assert back == m and "normalisation" not in back.metadata


def test_near_unit_gain_is_left_alone():
    d = good_dict()
    d["dynamics"]["yy"]["num"] = [2000.0 * (1 + 5e-10)]  # within the 1e-9 relative tolerance
    m = Model.from_dict(d)
    assert "normalisation" not in m.metadata
    assert m.dynamics["yy"].num.tolist() == [2000.0 * (1 + 5e-10)]


def test_normalisation_preserves_behaviour():
    # D_zz with DC gain 2 and weights w behaves as the normalised D_zz with weights 2 w: the plant on
    # the loaded model equals the exact ZOH response of the raw D_zz to the raw Gamma_zz. 1e-12
    # relative to the peak (observed ~1e-15: float64 discretisation vs the 40-digit computation)
    from piezo_uio.reference.plant import ReferencePlant, exact_zoh_response, play

    d = good_dict()
    d["dynamics"]["zz"]["num"] = [3e9]
    m = Model.from_dict(d)
    assert m.metadata["normalisation"] == {"zz": 2.0}
    U = np.stack([np.zeros(800), np.linspace(-8, 8, 800)], axis=1)  # Uy = 0: z = D_zz part only
    out = ReferencePlant(m).simulate(U)
    g_raw = 2.5 * U[:, 1] + 0.4 * play(U[:, 1], 1.5)
    raw_zz = exact_zoh_response([3e9], [1.0, 700.0, 6.25e6, 1.5e9], g_raw, 5e-05)
    assert np.max(np.abs(out[:, 1] - raw_zz)) <= 1e-12 * np.max(np.abs(raw_zz))


def test_constructor_requires_normalised_dynamics():
    m = Model.from_dict(good_dict())
    dyn = dict(m.dynamics)
    dyn["yy"] = Transfer([4000.0], [1.0, 2000.0])
    with pytest.raises(ModelError, match="dynamics.yy: DC gain 2.0 is not 1"):
        Model(m.sample_time, dyn, m.compliance, m.hysteresis)
    with pytest.raises(ModelError, match="metadata.units: reserved key"):
        Model(m.sample_time, m.dynamics, m.compliance, m.hysteresis, metadata={"units": {}})


def test_build_normalises_like_a_file():
    m = Model.build(
        5e-05,
        {k: (v["num"], v["den"]) for k, v in good_dict()["dynamics"].items()},
        [[0.8, 0.03], [0.02, 1.0]],
        {k: (v["thresholds"], v["weights"]) for k, v in good_dict()["hysteresis"].items()},
        metadata={"calibration": good_dict()["calibration"]},
        name="built",
    )
    assert m == Model.from_dict(good_dict())


@pytest.mark.parametrize("amplitude", [10.0, 5.0, 3.2])
def test_paper_loop_slope_closed_form_matches_the_reference_pi(amplitude):
    """The major-loop chord slope of the paper's PIs, sum_k w_k (A - r_k)+ / A, is what the reference PI
    gives on the turning points +A, -A, +A (paper weights and random ones of both signs)."""
    from piezo_uio.model.paper import PI_SHAPE, THRESHOLDS, _major_loop_slope
    from piezo_uio.reference.plant import ReferencePI

    rng = np.random.default_rng(3)
    shapes = [np.concatenate([[1.0], c * q ** np.arange(len(THRESHOLDS) - 1)]) for c, q in PI_SHAPE.values()]
    shapes += [rng.uniform(0.0, 1.0, len(THRESHOLDS)), -rng.uniform(0.0, 2.0, len(THRESHOLDS))]
    for w in shapes:
        g = ReferencePI(THRESHOLDS, w).run([amplitude, -amplitude, amplitude])
        simulated = (g[2] - g[1]) / (2.0 * amplitude)
        assert abs(_major_loop_slope(THRESHOLDS, w, amplitude) - simulated) <= 1e-12 * abs(simulated)


def test_paper_dict_is_as_printed():
    d = paper_dict()
    assert d["dynamics"]["yy"]["num"] == [683.8, 4.377e7, 1.641e11]
    assert d["dynamics"]["zy"]["den"] == [1.0, 1007.0, 1.041e7, 9.754e9]


# ----------------------------------------------------------------------------------------------
# bad files: each rejected with a message naming the file and the key
# ----------------------------------------------------------------------------------------------


def _set(path, value):
    def mutate(d):
        keys = path.split(".")
        node = d
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node[k]
        last = keys[-1]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    return mutate


def _del(path):
    def mutate(d):
        keys = path.split(".")
        node = d
        for k in keys[:-1]:
            node = node[k]
        del node[keys[-1]]
    return mutate


NAN, INF = math.nan, math.inf

BAD = [
    # missing keys
    *[(f"missing-{k}", _del(k), rf"{k}: missing key") for k in
      ("format", "version", "sample_time", "units", "dynamics", "compliance", "hysteresis")],
    ("missing-transfer", _del("dynamics.zy"), r"dynamics\.zy: missing key"),
    ("missing-den", _del("dynamics.zy.den"), r"dynamics\.zy\.den: missing key"),
    ("missing-num", _del("dynamics.yy.num"), r"dynamics\.yy\.num: missing key"),
    ("missing-pi", _del("hysteresis.zz"), r"hysteresis\.zz: missing key"),
    ("missing-weights", _del("hysteresis.yz.weights"), r"hysteresis\.yz\.weights: missing key"),
    ("missing-thresholds", _del("hysteresis.yz.thresholds"), r"hysteresis\.yz\.thresholds: missing"),
    ("missing-unit", _del("units.force"), r"units\.force: missing key"),
    # format / version / units
    ("wrong-format", _set("format", "piezo_uio.observer"), r"format: expected 'piezo_uio.model'"),
    ("wrong-version", _set("version", 3), r"version: unsupported version 3"),
    ("version-string", _set("version", "1"), r"version: unsupported version '1'"),
    ("version-bool", _set("version", True), r"version: unsupported version True"),
    ("wrong-unit", _set("units.force", "N"), r"units\.force: expected 'mN', got 'N'"),
    ("wrong-unit-um", _set("units.displacement", "m"), r"units\.displacement: expected 'um'"),
    ("extra-unit", _set("units.temperature", "K"), r"units\.temperature: unexpected unit key"),
    ("units-list", _set("units", ["s"]), r"units: expected a JSON object"),
    # wrong shapes / types
    ("compliance-3x2", _set("compliance", [[1, 2], [3, 4], [5, 6]]), r"compliance: wrong shape"),
    ("compliance-row", _set("compliance", [[1, 2], [3]]), r"compliance\[1\]: wrong shape"),
    ("compliance-scalar", _set("compliance", 1.0), r"compliance: wrong shape"),
    ("num-nested", _set("dynamics.yy.num", [[1.0]]), r"dynamics\.yy\.num\[0\]: wrong shape"),
    ("num-scalar", _set("dynamics.yy.num", 1.0), r"dynamics\.yy\.num: wrong shape"),
    ("num-string", _set("dynamics.yy.num", [1.0, "a"]), r"dynamics\.yy\.num\[1\]: expected a number"),
    ("num-bool", _set("dynamics.yy.num", [True]), r"dynamics\.yy\.num\[0\]: expected a number"),
    ("weights-object", _set("hysteresis.yy.weights", {"a": 1}), r"hysteresis\.yy\.weights: wrong"),
    ("transfer-list", _set("dynamics.yz", [1, 2]), r"dynamics\.yz: expected a JSON object"),
    ("dynamics-extra", _set("dynamics.xx", {"num": [1], "den": [1, 1]}),
     r"dynamics\.xx: unexpected key"),
    ("hysteresis-extra", _set("hysteresis.yx", {"thresholds": [0], "weights": [1]}),
     r"hysteresis\.yx: unexpected key"),
    ("sample-time-string", _set("sample_time", "5e-5"), r"sample_time: expected a number"),
    # non-finite numbers
    ("nan-den", _set("dynamics.zy.den.2", NAN), r"dynamics\.zy\.den\[2\]: non-finite number"),
    ("inf-num", _set("dynamics.yy.num.0", INF), r"dynamics\.yy\.num\[0\]: non-finite number"),
    ("nan-compliance", _set("compliance.1.0", NAN), r"compliance\[1\]\[0\]: non-finite number"),
    ("inf-weight", _set("hysteresis.yy.weights.1", -INF),
     r"hysteresis\.yy\.weights\[1\]: non-finite number"),
    ("nan-threshold", _set("hysteresis.zz.thresholds.1", NAN),
     r"hysteresis\.zz\.thresholds\[1\]: non-finite number"),
    ("nan-sample-time", _set("sample_time", NAN), r"sample_time: non-finite number"),
    # sample time
    ("sample-time-zero", _set("sample_time", 0), r"sample_time: must be > 0"),
    ("sample-time-negative", _set("sample_time", -5e-5), r"sample_time: must be > 0"),
    # dynamics
    ("den-leading-zero", _set("dynamics.yy.den", [0.0, 1.0, 2000.0]),
     r"dynamics\.yy\.den: leading coefficient den\[0\] is 0"),
    ("improper-equal", _set("dynamics.yy.num", [1.0, 2000.0]), r"dynamics\.yy: improper"),
    ("improper-higher", _set("dynamics.zy.num", [1.0, 2.0, 3.0, 9e6]), r"dynamics\.zy: improper"),
    ("den-empty", _set("dynamics.yy.den", []), r"dynamics\.yy\.den: empty"),
    ("unstable-real", _set("dynamics.yz.den", [1.0, 900.0, -1e5]),
     r"dynamics\.yz\.den: unstable: pole at 100"),
    ("unstable-imaginary", _set("dynamics.zy.den", [1.0, 0.0, 9e6]), r"dynamics\.zy\.den: unstable"),
    ("unstable-complex", _set("dynamics.zz.den", [1.0, -700.0, 6.25e6, 1.5e9]),
     r"dynamics\.zz\.den: unstable"),
    ("pole-at-zero", _set("dynamics.yy.den", [1.0, 2000.0, 0.0]),
     r"dynamics\.yy\.den: DC gain D\(0\) is infinite"),
    ("zero-at-zero", _set("dynamics.zy.num", [10.0, 0.0]), r"dynamics\.zy\.num: DC gain D\(0\) is 0"),
    ("num-all-zero", _set("dynamics.yy.num", [0.0]), r"dynamics\.yy\.num: DC gain D\(0\) is 0"),
    # PI
    ("pi-empty", _set("hysteresis.yy", {"thresholds": [], "weights": []}),
     r"hysteresis\.yy\.thresholds: empty PI"),
    ("pi-lengths", _set("hysteresis.yy.weights", [1.0, 2.0]),
     r"hysteresis\.yy: thresholds \(3\) and weights \(2\) differ in length"),
    ("threshold-negative", _set("hysteresis.zz.thresholds", [-0.5, 1.5]),
     r"hysteresis\.zz\.thresholds\[0\]: negative threshold"),
    ("thresholds-equal", _set("hysteresis.yy.thresholds", [0.0, 1.0, 1.0]),
     r"hysteresis\.yy\.thresholds\[2\]: thresholds must be strictly increasing"),
    ("thresholds-decreasing", _set("hysteresis.yy.thresholds", [0.0, 2.0, 1.0]),
     r"hysteresis\.yy\.thresholds\[2\]: thresholds must be strictly increasing"),
    ("weights-mixed", _set("hysteresis.yy.weights", [3.0, -0.5, 0.25]),
     r"hysteresis\.yy\.weights\[1\]: weight -0\.5 has the opposite sign.*mixed signs"),
    ("weights-mixed-negative-first", _set("hysteresis.zy.weights", [-0.05, 0.001]),
     r"hysteresis\.zy\.weights\[1\]: .*mixed signs"),
]


@pytest.mark.parametrize("name, mutate, message", BAD, ids=[b[0] for b in BAD])
def test_bad_file_rejected_naming_the_key(tmp_path, name, mutate, message):
    d = good_dict()
    mutate(d)
    p = write(tmp_path, d)
    with pytest.raises(ModelError) as info:
        Model.load(p)
    text = str(info.value)
    assert text.startswith(f"{p}: "), text  # names the file
    assert "\n" not in text  # one line, for the CLI
    assert re.search(message, text), text  # names the key path and the reason


def test_bad_dict_names_the_source():
    d = good_dict()
    del d["dynamics"]["zy"]["den"]
    with pytest.raises(ModelError, match=r"^model\.json: dynamics\.zy\.den: missing key$"):
        Model.from_dict(d, source="model.json")


def test_top_level_not_an_object(tmp_path):
    p = tmp_path / "list.json"
    p.write_text("[1, 2]")
    with pytest.raises(ModelError, match=r"list\.json: top level: expected a JSON object"):
        Model.load(p)


def test_invalid_json_names_line_and_column(tmp_path):
    p = tmp_path / "broken.json"
    p.write_text('{\n "format": "piezo_uio.model",\n "version": 1,,\n}')
    with pytest.raises(ModelError, match=r"broken\.json: line 3 column \d+: invalid JSON"):
        Model.load(p)


def test_missing_file(tmp_path):
    with pytest.raises(ModelError, match=r"nope\.json: cannot read"):
        load_model(tmp_path / "nope.json")


def test_paper_spelled_as_a_path_is_a_file(tmp_path):
    with pytest.raises(ModelError, match="cannot read"):
        load_model(str(tmp_path / "paper"))


# ----------------------------------------------------------------------------------------------
# atomic save
# ----------------------------------------------------------------------------------------------


def _files(directory):
    return sorted(os.listdir(directory))


def test_save_unserialisable_metadata_leaves_nothing(tmp_path):
    d = good_dict()
    d["calibration"] = {"ok": 1}
    m = Model.from_dict(d)
    bad = Model(m.sample_time, m.dynamics, m.compliance, m.hysteresis,
                metadata={"calibration": {1, 2}}, name="bad")
    target = tmp_path / "out.json"
    with pytest.raises(ModelError, match=r"out\.json: cannot save"):
        bad.save(target)
    assert _files(tmp_path) == []
    # an existing file is left as it was
    m.save(target)
    before = target.read_bytes()
    with pytest.raises(ModelError):
        bad.save(target)
    assert target.read_bytes() == before
    assert _files(tmp_path) == ["out.json"]


def test_save_failure_during_replace_leaves_old_file(tmp_path, monkeypatch):
    m = Model.from_dict(good_dict())
    target = tmp_path / "out.json"
    m.save(target)
    before = target.read_bytes()
    d = good_dict()
    d["calibration"] = "changed"
    other = Model.from_dict(d)

    def fail(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(ModelError, match=r"out\.json: cannot save: No space left on device"):
        other.save(target)
    monkeypatch.undo()
    assert target.read_bytes() == before
    assert _files(tmp_path) == ["out.json"]


def test_save_overwrites_completely(tmp_path):
    target = tmp_path / "out.json"
    target.write_text("x" * 100000)
    m = Model.from_dict(good_dict())
    m.save(target)
    assert Model.load(target) == m


def test_save_in_current_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    m = Model.from_dict(good_dict())
    m.save("rel.json")
    assert Model.load("rel.json") == m
    assert _files(tmp_path) == ["rel.json"]


def test_saved_file_has_no_nan(tmp_path):
    # allow_nan=False: the file is strict JSON (other tools can read it)
    m = paper_model()
    p = tmp_path / "p.json"
    m.save(p)
    text = p.read_text()
    assert "NaN" not in text and "Infinity" not in text
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard constant {c}"))


def test_model_copy_is_independent():
    d = good_dict()
    m = Model.from_dict(d)
    d["calibration"]["operator"] = "changed"
    assert m.metadata["calibration"]["operator"] == "x"  # kept verbatim, deep-copied
    m2 = copy.deepcopy(m)
    assert m2 == m
