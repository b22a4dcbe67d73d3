"""Model file version 2 (docs/hysteresis.md): kinds, creep, voltage range; the Python front-end seam."""

from __future__ import annotations

import json

import numpy as np
import pytest

from piezo_uio.errors import ModelError
from piezo_uio.hysteresis.front_end import build_operator
from piezo_uio.model.hysteresis_params import APIParams, CreepParams, PIParams, PreisachParams
from piezo_uio.model.model import Model
from piezo_uio.model.paper import paper_model


def _v2_model(kind="preisach", creep=True, vrange=True):
    base = paper_model()
    hyst = {}
    rng = np.random.default_rng(0)
    for k, p in base.hysteresis.items():
        cr = CreepParams([0.01, 0.3], [0.02, 0.01]) if creep else None
        if kind == "api":
            hyst[k] = APIParams(p.thresholds, p.weights, [0.001 * np.sign(p.weights[0]), 0.0], cr)
        elif kind == "preisach":
            e = np.linspace(-10.5, 10.5, 15)
            w = np.abs(rng.standard_normal(105)) * 0.05 * np.sign(p.weights[0])
            hyst[k] = PreisachParams(e, w, cr)
        else:
            hyst[k] = PIParams(p.thresholds, p.weights, cr)
    return Model(base.sample_time, dict(base.dynamics), base.compliance, hyst,
                 voltage_range={"Uy": (-7.0, 7.0), "Uz": (-6.5, 7.5)} if vrange else None)


@pytest.mark.parametrize("kind", ["pi", "api", "preisach"])
def test_v2_round_trip(tmp_path, kind):
    m = _v2_model(kind)
    p = tmp_path / "m.json"
    m.save(p)
    d = json.loads(p.read_text())
    assert d["version"] == 2 and d["hysteresis"]["yy"]["kind"] == kind
    assert d["hysteresis"]["zz"]["creep"]["time_constants"] == [0.01, 0.3]
    assert d["voltage_range"] == {"Uy": [-7.0, 7.0], "Uz": [-6.5, 7.5]}
    m2 = Model.load(p)
    assert m2 == m and m2.voltage_range == {"Uy": (-7.0, 7.0), "Uz": (-6.5, 7.5)}
    assert m2.hysteresis["yz"] == m.hysteresis["yz"]


def test_version_written_only_when_needed(tmp_path):
    m = paper_model()
    assert m.file_version == 1 and m.to_dict()["version"] == 1
    assert "kind" not in m.to_dict()["hysteresis"]["yy"]
    # a classical PI with a voltage range, or with creep, needs version 2
    assert _v2_model("pi", creep=False, vrange=True).to_dict()["version"] == 2
    assert _v2_model("pi", creep=True, vrange=False).to_dict()["version"] == 2
    # a version 1 file loads as classical PI without creep
    p = tmp_path / "v1.json"
    m.save(p)
    m1 = Model.load(p)
    assert m1.is_classical_pi and all(h.creep is None for h in m1.hysteresis.values())


def test_dc_normalisation_scales_every_weight_but_not_creep():
    m = _v2_model("preisach")
    d = m.to_dict()
    for kind in ("preisach", "api"):
        m = _v2_model(kind)
        d = m.to_dict()
        d["dynamics"]["yy"]["num"] = [x * 3.0 for x in d["dynamics"]["yy"]["num"]]
        m3 = Model.from_dict(d)
        assert m3.normalisation == {"yy": pytest.approx(3.0)}
        h, h3 = m.hysteresis["yy"], m3.hysteresis["yy"]
        np.testing.assert_allclose(h3.weights, 3.0 * h.weights, rtol=1e-15)
        if kind == "api":
            np.testing.assert_allclose(h3.poly, 3.0 * h.poly, rtol=1e-15)
        assert h3.creep == h.creep
        u = 6 * np.sin(np.linspace(0, 12, 3000))
        np.testing.assert_allclose(build_operator(h3, m.sample_time).run(u),
                                   3.0 * build_operator(h, m.sample_time).run(u), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("mutate, msg", [
    (lambda d: d.update(voltage_range={"Uy": [1, -1], "Uz": [0, 1]}), r"voltage_range.Uy: min 1.0 > max"),
    (lambda d: d.update(voltage_range={"Uy": [1], "Uz": [0, 1]}), r"voltage_range.Uy: wrong shape"),
    (lambda d: d.update(voltage_range={"Uy": [0, 1]}), r"voltage_range.Uz: missing key"),
    (lambda d: d.update(version=1), r"hysteresis.yy.kind: unexpected key for kind 'pi'"),
    (lambda d: d["hysteresis"]["zy"].update(kind="preisach"), r"hysteresis.zy.thresholds: unexpected key for kind .preisach."),
])
def test_bad_v2_files_name_the_key(tmp_path, mutate, msg):
    d = _v2_model("pi").to_dict()
    mutate(d)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    with pytest.raises(ModelError, match=r"bad.json: " + msg):
        Model.load(p)


def test_general_front_end_runtime_equals_the_classical_pi_runtime():
    """A classical PI written as an api with a zero polynomial runs on the general compiled front end
    (_core.PlantGeneral / ObserverGeneral); plant and observer must give the classical PI runtime's
    numbers (different summation order only: 1e-9 um / 1e-7 mN against signals of ~50 um / ~10 mN)."""
    from piezo_uio.observer.design import design_observer
    from piezo_uio.runtime.front_end import is_classical_pi, model_front_end
    from piezo_uio.runtime.plant import Estimator, Plant

    base = paper_model()
    api = Model(base.sample_time, dict(base.dynamics), base.compliance,
                {k: APIParams(p.thresholds, p.weights, [0.0]) for k, p in base.hysteresis.items()})
    assert is_classical_pi(model_front_end(base)) and not is_classical_pi(model_front_end(api))
    t = np.arange(6000) * base.sample_time
    U = np.column_stack([5 * np.sin(2 * np.pi * 7 * t), 4 * np.sin(2 * np.pi * 3 * t + 1)])
    F = np.column_stack([2 * np.sin(2 * np.pi * 5 * t), np.zeros_like(t)])
    U[100] = np.nan
    d_c = Plant(base).simulate(U, F)
    pp = Plant(api)
    d_p = np.vstack([pp.simulate(U[:2500], F[:2500]), pp.simulate(U[2500:], F[2500:])])
    np.testing.assert_allclose(d_p, d_c, rtol=0, atol=1e-9)
    obs = design_observer(base)
    delta = d_c + 0.005 * np.random.default_rng(1).standard_normal(d_c.shape)
    delta[300] = np.nan
    a = Estimator(obs, base).run(U, delta)
    e = Estimator(obs, api)
    b1 = e.run(U[:3000], delta[:3000])
    b2 = e.run(U[3000:], delta[3000:])
    np.testing.assert_allclose(np.vstack([b1.F_hat, b2.F_hat]), a.F_hat, rtol=0, atol=1e-7)
    np.testing.assert_allclose(np.vstack([b1.x_hat, b2.x_hat]), a.x_hat, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(np.r_[b1.status, b2.status], a.status)
    e.reset()
    rows, st = e.run_rows(t, U, delta)
    np.testing.assert_allclose(rows[:, 1:3], a.F_hat, rtol=0, atol=1e-7)
    assert rows.shape[1] == 6 + obs.nx


def test_estimate_cli_runs_a_preisach_creep_model(tmp_path, capsys):
    """The whole estimate path (CLI, streaming writer, error sums) on a version 2 model: the log is
    simulated with the same model, so the force estimate stays near the true force (the observer's
    transient and 5 nm of noise: 0.5 mN after the first 50 ms)."""
    from piezo_uio.cli import main
    from piezo_uio.logs import write_csv_atomic
    from piezo_uio.runtime.plant import Plant

    m = _v2_model("preisach")
    mp = tmp_path / "m.json"
    m.save(mp)
    n = 6000
    t = np.arange(n) * m.sample_time
    U = np.column_stack([4 * np.sin(2 * np.pi * 3 * t), 3 * np.sin(2 * np.pi * 2 * t)])
    F = np.column_stack([2 * (t > 0.1), np.zeros(n)])
    delta = Plant(Model.load(mp)).simulate(U, F) + 0.005 * np.random.default_rng(2).standard_normal((n, 2))
    log = tmp_path / "log.csv"
    write_csv_atomic(str(log), ["t", "Uy", "Uz", "y", "z", "Fy", "Fz"], [np.column_stack([t, U, delta, F])])
    out = tmp_path / "est.csv"
    assert main(["estimate", str(mp), str(log), "-o", str(out), "--summary", str(tmp_path / "s.json"), "-q"]) == 0
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    assert rows.shape[0] == n
    late = t > 0.15
    assert np.max(np.abs(rows[late, 1] - F[late, 0])) < 0.5
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["errors"]["Fy"]["samples"] == n
