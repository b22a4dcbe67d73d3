"""estimate --smooth (piezo_uio.pipeline.smooth): the fixed-interval smoother against an independent RTS, its
accuracy and lag against the causal observers, invalid samples, the CLI output."""

from __future__ import annotations

import os

import numpy as np
import pytest
import scipy.linalg

from piezo_uio.cli import main
from piezo_uio.logs import LogChunk, write_log_csv
from piezo_uio.model.loader import load_model
from piezo_uio.observer.design import design_observer
from piezo_uio.observer.smoother import SmootherModel
from piezo_uio.pipeline.smooth import smooth_arrays
from piezo_uio.runtime.plant import Estimator
from piezo_uio.sim.scenarios import fig5_null_force, fig6_pushes, metrics, simulate_lab


@pytest.fixture(scope="module")
def paper():
    return load_model("paper")


@pytest.fixture(scope="module")
def observers(paper):
    return {m: design_observer(paper, method=m) for m in ("uio", "kalman")}


def _rts_reference(obs, U, delta, model):
    """Textbook RTS on the Kalman model, in numpy (independent of smooth.py's Bryson-Frazier form and
    of its compiled runtime): filter with the steady-state gain, backward with J = Pf Aa^T P^-1."""
    from piezo_uio.sim.scenarios import _gamma

    g = obs.gains
    Aa, Ba, Ca, Q, R, L = (np.asarray(g[k]) for k in ("Aa", "Ba", "Ca", "Q", "R", "L"))
    P = scipy.linalg.solve_discrete_are(Aa.T, Ca.T, Q, R)
    Pf = (np.eye(len(Aa)) - L @ Ca) @ P
    J = Pf @ Aa.T @ np.linalg.inv(P)
    gam = _gamma(model, U)
    N = len(U)
    xp = np.zeros(len(Aa))
    XF, XP = np.zeros((N, len(Aa))), np.zeros((N, len(Aa)))
    for k in range(N):
        xf = xp + L @ (delta[k] - Ca @ xp)
        XF[k] = xf
        xp = Aa @ xf + Ba @ gam[k]
        XP[k] = xp  # xp[k+1]
    xs = XF[-1].copy()
    XS = np.zeros_like(XF)
    XS[-1] = xs
    for k in range(N - 2, -1, -1):
        xs = XF[k] + J @ (xs - XP[k])
        XS[k] = xs
    return XS


def test_smoother_equals_an_independent_rts(paper, observers):
    sc = fig6_pushes(paper.sample_time, duration=0.3, starts=(0.05, 0.15), rise=0.05, hold=0.05)
    lab = simulate_lab(paper, sc, seed=3)
    kal = observers["kalman"]
    XS = _rts_reference(kal, sc["U"], lab["delta"], paper)
    # (the reference starts from zero: so does the smoother here; its remanent start has its own test,
    # test_initial_state_core.py)
    r = smooth_arrays(kal, sc["U"], lab["delta"], model=paper, initial_state="demagnetised")
    n = kal.nx
    # two implementations of one linear smoother in double precision: forces ~10 mN, agreement to
    # 1e-9 mN (rounding of 16-state recursions over 6000 samples, no approximation in either)
    np.testing.assert_allclose(r["F_hat"], XS[:, n:n + 2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(r["x_hat"], XS[:, :n], rtol=0, atol=1e-9)
    # the smoother of a uio observer runs on the Kalman model of the same model: the same numbers
    r2 = smooth_arrays(observers["uio"], sc["U"], lab["delta"], model=paper, initial_state="demagnetised")
    np.testing.assert_allclose(r2["F_hat"], r["F_hat"], rtol=0, atol=1e-12)


def test_smoother_beats_the_causal_observers_on_the_demo_scenario(paper, observers):
    # the demo scenario (paper model, 5 nm noise): measured 0.0005 / 0.0005 mN null-force max smoothed
    # against 0.0015 / 0.0012 (uio) and 0.0029 / 0.0019 (kalman); tracking RMS 0.005 against 0.025 / 0.029
    Ts = paper.sample_time
    sm = SmootherModel(observers["uio"], paper)
    for sc, key, factor in ((fig5_null_force(Ts), "max", 0.6), (fig6_pushes(Ts), "rms", 0.5)):
        lab = simulate_lab(paper, sc, seed=0)
        smooth = metrics(sc["t"], sc["F"], smooth_arrays(sm, sc["U"], lab["delta"])["F_hat"], sc["step_times"])
        for method, obs in observers.items():
            causal = metrics(sc["t"], sc["F"], Estimator(obs, paper).run(sc["U"], lab["delta"]).F_hat,
                             sc["step_times"])
            for ax in range(2):
                print(f"{sc['name']} {method} axis {ax}: {key} causal {causal[key][ax]:.5f}, "
                      f"smoothed {smooth[key][ax]:.5f} mN")
                assert smooth[key][ax] <= factor * causal[key][ax]


def test_smoother_has_no_lag_on_a_force_step(paper, observers):
    Ts = paper.sample_time
    N = int(0.2 / Ts)
    k0 = N // 2
    t = np.arange(N) * Ts
    F = np.zeros((N, 2))
    F[k0:, 0] = 5.0  # 5 mN step on Fy
    F[k0 + 200:, 1] = -3.0  # and -3 mN on Fz 10 ms later
    sc = {"U": np.zeros((N, 2)), "F": F, "t": t}
    lab = simulate_lab(paper, sc, seed=5)
    r = smooth_arrays(observers["uio"], sc["U"], lab["delta"], model=paper)
    for ax, (ks, amp) in enumerate(((k0, 5.0), (k0 + 200, -3.0))):
        f = r["F_hat"][:, ax] / amp
        cross = int(np.flatnonzero(f > 0.5)[0])
        # the 50 % crossing within two samples of the step (the force acts on delta one sample later)
        assert abs(cross - ks) <= 2, (ax, cross - ks)
        causal = Estimator(observers["uio"], paper).run(sc["U"], lab["delta"]).F_hat[:, ax] / amp
        c_cross = int(np.flatnonzero(causal > 0.5)[0])
        print(f"axis {ax}: 50 % crossing smoothed {cross - ks:+d} samples, causal uio {c_cross - ks:+d}")
        assert c_cross - ks >= 20  # the causal 40 Hz filter lags by ~1 ms (a check that the test can fail)


def test_invalid_samples_skip_the_update(paper, observers):
    sc = fig6_pushes(paper.sample_time, duration=0.6, starts=(0.05, 0.3), rise=0.1, hold=0.1)
    lab = simulate_lab(paper, sc, seed=2)
    delta = lab["delta"].copy()
    bad = np.zeros(len(delta), bool)
    bad[[500, 501, 502, 4000, 9000]] = True
    delta[bad, 1] = np.nan
    r = smooth_arrays(observers["uio"], sc["U"], delta, model=paper)
    assert np.all(np.isfinite(r["F_hat"])) and np.all(np.isfinite(r["x_hat"]))
    np.testing.assert_array_equal(r["valid"], ~bad)
    clean = smooth_arrays(observers["uio"], sc["U"], lab["delta"], model=paper)
    # five missing samples of 12000 change the estimate by less than its own noise (~0.005 mN RMS)
    assert np.max(np.abs(r["F_hat"] - clean["F_hat"])) < 0.01
    # and it stays better than the causal observer on the same log with the same missing samples
    e = metrics(sc["t"], sc["F"], r["F_hat"])
    c = metrics(sc["t"], sc["F"], Estimator(observers["uio"], paper).run(sc["U"], delta).F_hat)
    assert e["rms"][0] < c["rms"][0] and e["rms"][1] < c["rms"][1]


def test_cli_estimate_smooth_output_format(tmp_path, paper):
    sc = fig6_pushes(paper.sample_time, duration=0.4, starts=(0.05, 0.2), rise=0.05, hold=0.05)
    lab = simulate_lab(paper, sc, seed=4)
    delta = lab["delta"].copy()
    delta[100] = np.nan
    log = tmp_path / "push.csv"
    write_log_csv(log, LogChunk(t=sc["t"], U=sc["U"], delta=delta, F=sc["F"], first_row=0))
    out_c, out_s = tmp_path / "causal.csv", tmp_path / "smooth.csv"
    assert main(["estimate", "paper", str(log), "-o", str(out_c), "--summary", str(tmp_path / "c.json"), "-q"]) == 0
    assert main(["estimate", "paper", str(log), "-o", str(out_s), "--smooth", "--summary",
                 str(tmp_path / "s.json"), "-q"]) == 0
    head_c = out_c.read_text().splitlines()[0]
    text = out_s.read_text().splitlines()
    assert text[0] == head_c  # same columns: t, Fy_hat, Fz_hat, y_hat, z_hat, x1..xn, valid
    a = np.loadtxt(out_s, delimiter=",", skiprows=1)
    c = np.loadtxt(out_c, delimiter=",", skiprows=1)
    assert a.shape == c.shape
    np.testing.assert_array_equal(a[:, 0], c[:, 0])
    np.testing.assert_array_equal(a[:, -1], c[:, -1])  # valid: 0 at the NaN sample only
    assert a[100, -1] == 0 and a[:, -1].sum() == len(a) - 1
    import json

    s = json.loads((tmp_path / "s.json").read_text())
    c = json.loads((tmp_path / "c.json").read_text())
    assert s["smoothed"] is True and s["invalid_samples"] == 1
    for ax in ("Fy", "Fz"):
        assert s["errors"][ax]["rms_error_mN"] < c["errors"][ax]["rms_error_mN"]
    assert sorted(os.listdir(tmp_path)) == ["c.json", "causal.csv", "push.csv", "s.json", "smooth.csv"]  # no temp
    # the npy format too
    assert main(["estimate", "paper", str(log), "-o", str(tmp_path / "s.npy"), "--smooth", "-q"]) == 0
    b = np.load(tmp_path / "s.npy")
    np.testing.assert_allclose(b, a, rtol=1e-8, atol=1e-9)  # CSV keeps 9 significant digits
    # the input is never overwritten
    before = log.read_bytes()
    assert main(["estimate", "paper", str(log), "-o", str(log), "--smooth", "-q"]) == 1
    assert log.read_bytes() == before


def test_chunked_log_equals_the_in_memory_smoother(tmp_path, paper, observers, monkeypatch):
    """The streamed smoother (forward in reader chunks, backward in blocks over the on-disk store) gives
    the numbers of the in-memory one: block and chunk boundaries (here 777 and 1000 samples, not
    multiples of each other) change nothing."""
    import piezo_uio.pipeline.smooth as smooth

    sc = fig6_pushes(paper.sample_time, duration=0.25, starts=(0.02, 0.12), rise=0.05, hold=0.03)
    lab = simulate_lab(paper, sc, seed=6)
    delta = lab["delta"].copy()
    delta[[10, 999, 1000, 3001]] = np.nan
    log = tmp_path / "log.npy"
    from piezo_uio.logs import write_npy

    write_npy(log, LogChunk(t=sc["t"], U=sc["U"], delta=delta, F=sc["F"], first_row=0))
    monkeypatch.setattr(smooth, "BLOCK", 777)
    res = smooth.smooth_log(observers["uio"], str(log), str(tmp_path / "out.npy"), chunk_size=1000, quiet=True)
    assert res["samples"] == len(sc["t"]) and res["invalid_samples"] == 4
    out = np.load(tmp_path / "out.npy")
    ref = smooth_arrays(observers["uio"], sc["U"], delta, model=paper)
    # the same double-precision operations in another grouping: 1e-12 mN / um
    np.testing.assert_allclose(out[:, 1:3], ref["F_hat"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(out[:, 3:5], ref["delta_hat"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(out[:, -1], ref["valid"].astype(float))


def test_smooth_reports_the_checks_of_estimate(tmp_path, paper):
    """The smoother's summary has the checks of the causal estimate (one summary path): the warning for
    voltages outside the model's calibrated range, and the finite samples beyond the input bound counted
    as invalid, with the same figures and warnings as ``estimate``."""
    import dataclasses

    from piezo_uio.limits import INPUT_LIMIT
    from piezo_uio.pipeline.estimate import estimate_log
    from piezo_uio.pipeline.smooth import smooth_log

    model = dataclasses.replace(paper, voltage_range={"Uy": (-1.0, 1.0), "Uz": (-1.0, 1.0)})
    obs = design_observer(model, method="kalman")
    sc = fig6_pushes(paper.sample_time, duration=0.1, starts=(0.02, 0.05), rise=0.02, hold=0.01)
    lab = simulate_lab(paper, sc, seed=3)
    U = sc["U"].copy()
    U[:, 0] += 2.0  # Uy leaves [-1, 1] V
    delta = lab["delta"].copy()
    delta[50, 0] = 2 * INPUT_LIMIT  # finite, but no measurement
    log = tmp_path / "log.npy"
    from piezo_uio.logs import write_npy

    write_npy(log, LogChunk(t=sc["t"], U=U, delta=delta, F=sc["F"], first_row=0))
    s = smooth_log(obs, str(log), str(tmp_path / "s.npy"), quiet=True)
    c = estimate_log(obs, str(log), str(tmp_path / "c.npy"), quiet=True)
    assert s["invalid_samples"] == c["invalid_samples"] == 1
    assert any("outside [-1, 1] V" in w and w.startswith("the voltages leave") for w in s["warnings"])
    assert any("1 finite sample(s) treated as invalid" in w for w in s["warnings"])
    assert s["warnings"] == c["warnings"]
