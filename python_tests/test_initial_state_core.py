"""The remanent start in the compiled core (``Observer::start_at_rest``, ``find_rest_excursion``), step
for step against the numpy reference (the numpy operators in the excursion's state, the runtime form
settled at rest), the smoother's start, and the command line's --initial-state / --initial-force."""

from __future__ import annotations

import json

import numpy as np
import pytest

from piezo_uio.cli import main
from piezo_uio.hysteresis.initial_state import gamma_from, start_operator
from piezo_uio.model.conventions import TRANSFERS, input_index
from piezo_uio.model.model import Model
from piezo_uio.model.paper import paper_model
from piezo_uio.observer.design import design_observer
from piezo_uio.reference.runtime_form import run_runtime_form, settle_runtime_form
from piezo_uio.runtime.front_end import example_front_end
from piezo_uio.runtime.initial_state import excursion_input, find_initial_state, settle_samples
from piezo_uio.runtime.plant import Estimator, Plant


@pytest.fixture(scope="module", params=["pi", "everett"])
def observer(request):
    m = paper_model()
    obs = design_observer(m)
    if request.param == "everett":  # a general front end: everett with two creep modes on yy, zz
        fe = example_front_end(m, cells=12, kind="everett")
        obs.model = Model.from_dict({**obs.model.to_dict(), "version": 2, "hysteresis": fe})
    return obs


def _remanent_log(model, v=(4.0, -3.0), seconds=0.3):
    """Rest for 50 ms, then sines on both inputs: the plant after an earlier excursion v the log does
    not contain (null force)."""
    Ts = model.sample_time
    t = np.arange(int(round(seconds / Ts))) * Ts
    on = t > 0.05
    U = np.column_stack([3.0 * np.sin(2 * np.pi * 8 * (t - 0.05)) * on, -2.5 * np.sin(2 * np.pi * 11 * (t - 0.05)) * on])
    H = excursion_input(v, Ts, model.hysteresis)
    d = Plant(model).simulate(np.r_[H, U])[H.shape[0]:]
    return U, d


def _reference(obs, est, U, delta, v, rest=None):
    """The numpy reference of a start at rest: each transfer's operator in the state of the excursion
    v (hysteresis.initial_state), the runtime form settled for settle_samples on ``rest`` (None: the
    state's own remanent displacement), then run over the log."""
    ts = float(obs.Ts)
    g = np.column_stack([gamma_from(est.front_end[k], ts, U[:, input_index(k)], v[input_index(k)]) for k in TRANSFERS])
    g0 = np.array([start_operator(est.front_end[k], ts, v[input_index(k)], 0.0).run(np.zeros(1))[0] for k in TRANSFERS])
    d0 = np.array([g0[0] + g0[1], g0[2] + g0[3]]) if rest is None else np.asarray(rest, float)
    w0 = settle_runtime_form(obs, g0, d0, settle_samples(obs))
    return run_runtime_form(obs, delta, g, w0=w0)


def test_start_at_rest_is_the_numpy_reference_step_for_step(observer):
    model = observer.model
    U, d = _remanent_log(model)
    est = Estimator(observer)
    v = np.array([2.6, -1.7])
    est.start(initial_state=v)  # a known excursion, settled on its own remanent displacement
    ch = est.run(U, d)
    ref = _reference(observer, est, U, d, v)
    # double in both, other summation orders over ~13000 settling steps: agreement to 1e-9 mN / um
    np.testing.assert_allclose(ch.F_hat, ref["F_hat"], atol=1e-9, rtol=0)
    np.testing.assert_allclose(ch.delta_hat, ref["delta_hat"], atol=1e-9, rtol=0)
    # the found start (default "estimate"): settled on the measured displacement at rest
    found = est.start(U, d)
    assert found.explained and found.at_rest
    ch = est.run(U, d)
    ref = _reference(observer, est, U, d, found.excursion, found.measured)
    np.testing.assert_allclose(ch.F_hat, ref["F_hat"], atol=1e-9, rtol=0)
    # and the bias of the remanence is gone (the demagnetised start reads it as a force)
    zero = Estimator(observer)
    zero.start(U, d, "demagnetised")
    late = slice(int(0.03 / model.sample_time), None)
    assert np.max(np.abs(zero.run(U, d).F_hat[late])) > 0.5
    assert np.max(np.abs(ch.F_hat[late])) <= 0.1  # [mN] (the 0.3 mN null-force target, with margin)


def test_the_core_search_agrees_with_the_numpy_search(observer):
    model = observer.model
    U, d = _remanent_log(model)
    est = Estimator(observer)
    found = find_initial_state(est.front_end, model.sample_time, U, d, {"Uy": (-10, 10), "Uz": (-10, 10)})
    (vy, vz), rem = est._core.find_rest_excursion(*found.measured, (-10.0, -10.0), (10.0, 10.0))
    # both explain the rest within their grids (numpy: 201 points and a least-squares polish; C++: 17
    # points and five finer levels, ~1 mV): within 5 nm of each other, half the 10 nm the numpy search
    # itself accepts as explained (runtime.initial_state: 0.01 um + 2 %)
    np.testing.assert_allclose(rem, found.remanent, atol=5e-3)
    np.testing.assert_allclose([vy, vz], found.excursion, atol=0.05)
    with pytest.raises(ValueError, match="not finite"):
        est._core.find_rest_excursion(float("nan"), 0.0, (-10.0, -10.0), (10.0, 10.0))
    with pytest.raises(ValueError, match="excursion"):
        est._core.start_at_rest(float("inf"), 0.0, 10)
    with pytest.raises(ValueError, match=">= 0"):
        est._core.start_at_rest(0.0, 0.0, -1)


def test_the_smoother_starts_from_the_remanent_state():
    from piezo_uio.pipeline.smooth import smooth_arrays

    model = paper_model()
    obs = design_observer(model)
    U, d = _remanent_log(model)
    late = slice(int(0.03 / model.sample_time), -int(0.03 / model.sample_time))
    zero = smooth_arrays(obs, U, d, initial_state="demagnetised")
    assert zero["initial_state"] is None
    assert np.max(np.abs(zero["F_hat"][late])) > 0.5
    res = smooth_arrays(obs, U, d)
    assert res["initial_state"].explained
    assert np.max(np.abs(res["F_hat"][late])) <= 0.1  # [mN] as the causal observer's start


def test_initial_force_starts_the_estimate_at_the_known_contact_force():
    model = paper_model()
    obs = design_observer(model)
    U, d = _remanent_log(model)
    F0 = np.array([2.0, -1.0])  # [mN], constant over the log: a contact that stays
    H = excursion_input((4.0, -3.0), model.sample_time, model.hysteresis)
    Fh = np.r_[np.zeros_like(H), np.tile(F0, (U.shape[0], 1))]
    Fh[:H.shape[0]] = F0  # (in contact during the hold too: the rest is loaded)
    dF = Plant(model).simulate(np.r_[H, U], Fh)[H.shape[0]:]
    est = Estimator(obs)
    found = est.start(U, dF, initial_force=F0)
    assert found.explained and found.summary()["initial_force_mN"] == [2.0, -1.0]
    F = est.run(U, dF).F_hat
    late = slice(int(0.03 / model.sample_time), None)
    assert np.max(np.abs(F[late] - F0)) <= 0.1  # [mN]: the known force is estimated, not read as remanence
    with pytest.raises(Exception, match="initial_force"):
        est.start(U, dF, "demagnetised", initial_force=F0)


def test_cli_initial_state_and_initial_force(tmp_path, capsys):
    from piezo_uio.logs import LogChunk, write_log_csv

    model = paper_model()
    U, d = _remanent_log(model)
    t = np.arange(U.shape[0]) * model.sample_time
    log = tmp_path / "remanent.csv"
    write_log_csv(log, LogChunk(t=t, U=U, delta=d, F=np.zeros_like(U), first_row=0))
    s = tmp_path / "s.json"
    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "e.csv"), "--summary", str(s)]) == 0
    out = capsys.readouterr().out
    assert "start at rest (no contact): remanent" in out
    st = json.loads(s.read_text())["initial_state"]
    assert st["assumption"] == "the log starts at rest with no contact" and st["explained"]
    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "z.csv"), "--summary", str(s),
                 "--initial-state", "zero", "-q"]) == 0
    res = json.loads(s.read_text())
    assert "initial_state" not in res and res["errors"]["Fy"]["max_error_mN"] > 0.5
    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "f.csv"), "--summary", str(s),
                 "--initial-force", "0.5,-0.25", "-q"]) == 0
    st = json.loads(s.read_text())["initial_state"]
    assert st["initial_force_mN"] == [0.5, -0.25] and "known force" in st["assumption"]
    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "s.csv"), "--summary", str(s),
                 "--smooth", "-q"]) == 0
    assert json.loads(s.read_text())["initial_state"]["explained"]
    capsys.readouterr()
    for bad in (["--initial-force", "1"], ["--initial-force", "a,b"], ["--initial-force", "1,nan"],
                ["--initial-force", "1,0", "--initial-state", "zero"]):
        assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "b.csv")] + bad) == 2
        err = capsys.readouterr().err
        assert "--initial-force" in err and err.count("\n") == 1
    # checked with the other options: before the observer file is opened (a missing one is not named)
    assert main(["estimate", str(tmp_path / "no_obs.json"), str(log), "-o", str(tmp_path / "b.csv"),
                 "--initial-force", "1"]) == 2
    assert "no_obs" not in capsys.readouterr().err
    # a start in contact that the remanence cannot explain: one warning line
    write_log_csv(log, LogChunk(t=t, U=U, delta=d + 30.0, F=np.zeros_like(U), first_row=0))
    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "c.csv")]) == 0
    warn = [ln for ln in capsys.readouterr().out.splitlines() if "not a remanent state" in ln]
    assert len(warn) == 1
