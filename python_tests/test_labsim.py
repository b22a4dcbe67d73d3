"""The lab-like simulator (piezo_uio.sim.labsim) and identify -> design -> estimate on it (issue 4 targets)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from piezo_uio.logs import read_log
from piezo_uio.sim.labsim import LOG_NAMES, VALIDATION_NAMES, EverettPreisach, LabPlant, end_to_end, log_creep


def _density(r, c):
    return np.exp(-r / 1.0) * np.exp(-((c - 0.3 - 0.15 * r) ** 2) / (2 * (1.2 + 0.35 * r) ** 2))


def test_lab_preisach_has_return_point_memory_and_wiping_out():
    op = EverettPreisach(_density)
    path = np.r_[np.linspace(0, 6, 61), np.linspace(6, -4, 101), np.linspace(-4, 3, 71)]
    minor = np.r_[np.linspace(3, -1, 41), np.linspace(-1, 3, 41)]
    g = op.run(np.r_[path, minor])
    assert abs(g[-1] - g[len(path) - 1]) < 1e-12 and np.ptp(g[len(path):]) > 0.1
    op.reset()
    a = op.run(np.r_[path, minor, np.linspace(3, 8, 51), np.linspace(8, 1, 71)])
    op.reset()
    b = op.run(np.r_[np.linspace(0, 8, 81), np.linspace(8, 1, 71)])
    assert abs(a[-1] - b[-1]) < 1e-12
    op.reset()
    assert abs(op.run(np.zeros(2))[-1]) < 1e-12  # demagnetised: 0 at rest
    # rate independent: the same turning points sampled 5x as finely
    turns = [0.0, 5.0, -3.0, 2.0, -1.0]
    coarse = np.concatenate([np.linspace(x, z, 21)[:-1] for x, z in zip(turns[:-1], turns[1:])])
    fine = np.concatenate([np.linspace(x, z, 101)[:-1] for x, z in zip(turns[:-1], turns[1:])])
    op.reset()
    gc = op.run(coarse)
    op.reset()
    np.testing.assert_allclose(op.run(fine)[::5], gc, atol=1e-12)


def test_lab_hysteresis_is_not_a_classical_pi():
    # the best 20-hysteron PI (bounded least squares on the thresholds A k / n) misses the lab's
    # direct hysteresis on a 6 V decaying sine by far more than the sensor noise (5 nm)
    from piezo_uio.identification.pi_fit import fit_prandtl_ishlinskii

    pl = LabPlant({"creep": (0.0, 1.0, 1.0, 1)})
    t = np.arange(40000) * 1e-3
    u = 6 * (1 - t / t[-1]) * np.sin(2 * np.pi * 0.2 * t)
    v = pl.hysteresis(np.column_stack([u, u]))
    for col in (0, 3):
        fit = fit_prandtl_ishlinskii(u[::4], v[::4, col], n_hysterons=20)
        assert fit.rms > 0.3, fit.rms  # um


def test_lab_creep_is_logarithmic_like():
    # a unit step creeps by about the same amount per decade of time (16 modes from 3 ms to 30 s)
    Ts = 1e-3
    v = np.ones(200000)
    g = log_creep(v, Ts, 0.025, 0.003, 30.0, 16)
    per_decade = [g[int(10 ** (e + 1) / Ts)] - g[int(10 ** e / Ts)] for e in (-2, -1, 0)]
    assert all(0.004 < d < 0.009 for d in per_decade), per_decade
    # and not the model's creep operator: its three modes (identify's log grid) fitted by least squares
    # to the step response leave a residual far above the fit's rounding
    from piezo_uio.identification.hysteresis_fit import CREEP_TAUS

    k = np.unique(np.geomspace(1, v.size - 1, 400).astype(int))
    t = (k + 1) * Ts
    X = np.column_stack([1 - np.exp(-t / tau) for tau in CREEP_TAUS])
    c, *_ = np.linalg.lstsq(X, g[k] - 1.0, rcond=None)
    assert np.max(np.abs(X @ c - (g[k] - 1.0))) > 5e-4


def test_lab_plant_is_outside_the_model_class_and_quantised():
    pl = LabPlant()
    U = np.zeros((4000, 2))
    U[1000:, 0] = 5.0
    sim = pl.simulate(U, seed=1)
    lsb = 100.0 / 2 ** 16
    q = sim["delta"] / lsb
    np.testing.assert_allclose(q, np.round(q), atol=1e-6)
    noise = sim["delta"][:900, 0] - sim["delta_true"][:900, 0]
    assert 0.004 < np.std(noise) < 0.006


#: the hysteresis classes of the quick end-to-end run (see the e2e fixture)
QUICK_CLASSES = "pi,api+creep"
#: the full run's quasi-static profiles: the recommended ones (piezo_uio.identification.excitation.DEFAULTS)
RECOMMENDED = {"sine_amplitude": 7.0, "sine_frequency": 0.1, "sine_periods": 5.0, "hold": 1.5}


@pytest.fixture(scope="module", params=["quick", pytest.param("full", marks=pytest.mark.slow)])
def e2e(request, tmp_path_factory):
    """end_to_end on the lab plant, twice: "full" is the default pipeline on the recommended profiles,
    identify's search over every hysteresis class included (about two minutes with the simulation of
    the logs on 2 cores: marked slow, run by ``pytest --full``); "quick" (the default ``pytest``) is the same
    end_to_end with identify restricted to QUICK_CLASSES and D(s) order 3, and shorter quasi-static
    logs (2 Hz, 2 periods, 0.1 s holds: 10 monotone runs, still a held-out selection; the step, push and validation
    logs are the same samples as the full run's), which proves the same pipeline (logs, identify,
    design, estimate, plots, the class table) and the targets that do not depend on the hysteresis
    model (tracking at U = 0, s_p: from the step and push logs)."""
    import functools

    import piezo_uio.identification.identify as ident

    out = tmp_path_factory.mktemp(f"e2e_{request.param}")
    lines = []
    with pytest.MonkeyPatch.context() as mp:
        if request.param == "quick":  # end_to_end takes identify_model from piezo_uio.identification.identify at its call
            # (and D(s) of order 3, the one the full run's comparison of 3 and 4 chooses on these step logs)
            mp.setattr(ident, "identify_model", functools.partial(ident.identify_model, hysteresis=QUICK_CLASSES,
                                                                  order=3))
        # full: the recommended profiles (what `piezo-uio excitation` writes by default: a 0.1 Hz decaying
        # sine of 5 periods after 1.5 s holds), on which the issues state their targets
        signals = (RECOMMENDED if request.param == "full" else
                   {"sine_frequency": 2.0, "sine_periods": 2, "hold": 0.1})
        files = end_to_end(str(out), echo=lines.append, **signals)
    return out, files, lines, end_to_end.last_result


def test_end_to_end_writes_logs_and_plots(e2e, request):
    from piezo_uio.identification.hysteresis_fit import parse_classes

    out, files, lines, res = e2e
    for name in LOG_NAMES + VALIDATION_NAMES:
        ch = read_log(res["logs"][name])
        assert len(ch.t) > 1000
    assert all(str(f).endswith(".png") for f in files) and len(files) >= 6
    assert (out / "identified_model.json").exists()
    # the calibration logs named as identify's options and the excitation profiles
    assert Path(res["logs"]["sine_y"]).name == "quasistatic_y.csv" and Path(res["logs"]["step_z"]).name == "step_z.csv"
    text = "\n".join(lines)
    print(text)
    assert "null_force" in text and "ARMAX" in text
    # the class table: every class of the default choice (or of the quick run's list), for every transfer
    sel = res["report"]["hysteresis_selection"]
    expected = set(parse_classes("auto" if request.node.callspec.params["e2e"] == "full" else QUICK_CLASSES))
    for key in ("yy", "yz", "zy", "zz"):
        assert {r["class"] for r in sel[key]} == expected
        assert sum(r["chosen"] for r in sel[key]) == 1
    assert "held-out" in text and "calibrated voltage range" in text


def test_lab_targets_tracking_and_compliance(e2e):
    # issue 12 targets that do not depend on the hysteresis model: force tracking at U = 0 and s_p
    _, _, _, res = e2e
    m = res["metrics"]
    assert max(m["pushes"]["rms"]) <= 0.05
    assert np.max(np.abs(res["compliance_error_pct"])[[0, 1], [0, 1]]) <= 2.0  # direct s_p within 2 %
    assert np.max(np.abs(res["compliance_error_pct"])) <= 5.0


#: the targets that depend on the hysteresis model: on the default pipeline (the full run) only, with
#: the recommended profiles (measured with `python tools/bench_remanent.py --recommended`, seed 0:
#: null-force max 0.118 / 0.105 mN from a demagnetised start, 0.119 / 0.118 after an earlier excursion
#: the log does not contain; sines + pushes RMS 0.155 / 0.153 and 0.068 / 0.115; tracking 0.027 / 0.027)
FULL_RUN_ONLY = pytest.mark.parametrize("e2e", [pytest.param("full", marks=pytest.mark.slow)], indirect=True)


def test_recommended_profiles_are_the_full_runs():
    from piezo_uio.identification.excitation import DEFAULTS

    assert RECOMMENDED == {"sine_amplitude": DEFAULTS["amplitude"], "sine_frequency": DEFAULTS["frequency"],
                           "sine_periods": DEFAULTS["periods"], "hold": DEFAULTS["hold"]}


@FULL_RUN_ONLY
def test_lab_target_combined(e2e):
    _, _, _, res = e2e
    assert max(res["metrics"]["combined"]["rms"]) <= 0.4  # [mN] the sines + pushes target of a demagnetised start


@FULL_RUN_ONLY
@pytest.mark.parametrize("axis", [0, 1])
def test_lab_target_null_force_demagnetised_start(e2e, axis):
    _, _, _, res = e2e
    # [mN] the target for logs that start demagnetised (outside 30 ms after the voltage steps)
    assert res["metrics"]["null_force"]["max_excluding"][axis] <= 0.15


@FULL_RUN_ONLY
def test_lab_targets_remanent_start(e2e):
    """Logs that start after an earlier excursion the log does not contain (Uy 4 V, Uz -3 V), the
    initial state found from their first samples at rest (the default): the issue's targets [mN]."""
    _, _, _, res = e2e
    m = res["metrics"]
    assert max(m["null_force_remanent"]["max_excluding"]) <= 0.3
    assert max(m["pushes_remanent"]["rms"]) <= 0.05
    assert max(m["combined_remanent"]["rms"]) <= 0.3
    # from the demagnetised state instead, the remanence is a bias of several mN (measured 6.6 / 3.6)
    assert max(m["null_force_remanent (from 0)"]["max_excluding"]) > 1.0


def test_no_lab_log_is_clipped(e2e):
    _, _, lines, res = e2e
    assert all(v == [0, 0] for v in res["saturated_samples"].values()), res["saturated_samples"]
    assert not any("WARNING" in ln for ln in lines)


def test_default_lab_plant_gives_an_invertible_model(e2e):
    """The default lab simulator (1.5 kHz sensor; seed 0, the end-to-end run's logs): identify chooses an
    invertible candidate and design's default is the paper's UIO (measured: order 3, max |z| 0.9984, the
    lightly damped zeros of the ~505 Hz modes). The D(s) choice comes from the step logs alone: the same
    for the quick and the full run. (Moved from test_identify_selection, where it ran one more identify.)"""
    from piezo_uio.identification.selection import zero_margin
    from piezo_uio.model.realization import discretize
    from piezo_uio.observer.design import invariant_zeros

    _, _, _, res = e2e
    model, rep, obs = res["model"], res["report"], res["observer"]
    c = rep["selection"]["candidates"][rep["selection"]["chosen"]]
    assert c["invertible"] and c["max_zero_abs"] <= 1 - zero_margin(model.sample_time)
    assert obs.method == "uio" and obs.report["stable"]  # end_to_end designs with the defaults
    # the zeros the model carries are those of design's own check
    pl = discretize(model)
    assert abs(np.max(np.abs(invariant_zeros(pl.Ad, pl.BF, pl.C))) - c["max_zero_abs"]) < 1e-9


def test_clipping_is_reported_and_was_the_y_tail(tmp_path):
    """With the earlier +-50 um ADC range the null-force log clips during the ringing of the 12 V steps;
    write_lab_logs counts the clipped samples and notes them in the log, which still reads."""
    from piezo_uio.sim.labsim import write_lab_logs

    pl = LabPlant({"adc_range": 50.0})
    sim = pl.simulate(*_twelve_volt_step(pl.sample_time), seed=3)
    assert sim["saturated"][:, 0].sum() > 50
    assert np.all(np.abs(sim["delta"][sim["saturated"]]) >= 50.0 - 2 * 100.0 / 2 ** 16)
    sim100 = LabPlant().simulate(*_twelve_volt_step(pl.sample_time), seed=3)
    assert not sim100["saturated"].any()
    assert np.max(np.abs(sim100["delta"][:, 0])) > 60.0  # the swing the old range could not hold
    paths = write_lab_logs(str(tmp_path), plant=pl, sine_frequency=2.0, sine_periods=2, hold=0.1)
    sat = write_lab_logs.last_saturated
    assert sat["null_force"][0] > 100 and sat["push_y"] == [0, 0]
    ch = read_log(paths["null_force"])
    assert len(ch.t) > 1000


def _twelve_volt_step(Ts):
    n = int(round(0.06 / Ts))
    U = np.zeros((n, 2))
    U[: n // 3, 0] = 6.0
    U[n // 3:, 0] = -6.0
    U[: n // 3, 0] *= np.minimum(1.0, np.arange(n // 3) / (n // 6))  # a ramp up: no ringing before
    return U, None


def test_everett_of_one_pair_is_the_array_version():
    """The simulator's per-reversal term (EverettPreisach._everett1, Python floats) gives exactly the
    value of its numpy version, inside and beyond the bound, and NaN for NaN."""
    op = EverettPreisach(lambda r, m: np.exp(-r / 3 - m * m / 20), cells=60, demag_steps=20)
    rng = np.random.default_rng(1)
    for _ in range(500):
        a, b = sorted(rng.uniform(-14, 14, 2))[::-1]
        assert op._everett1(a, b) == float(op.everett(a, b)), (a, b)
    assert op._everett1(op.bound, -op.bound) == float(op.everett(op.bound, -op.bound))
    assert np.isnan(op._everett1(float("nan"), 1.0))


def test_remanent_starts_are_in_the_validation_set(e2e):
    """The validation logs include each experiment after an earlier excursion the log does not contain,
    and the end to end reports both (the observer still starts from the demagnetised state)."""
    from piezo_uio.sim.labsim import DEMAGNETISED_NAMES, REMANENT_NAMES

    _, _, lines, res = e2e
    assert set(REMANENT_NAMES) <= set(res["metrics"]) and set(DEMAGNETISED_NAMES) <= set(res["metrics"])
    text = "\n".join(lines)
    assert "after an earlier excursion the logs do not contain" in text and "null_force_remanent" in text
    demag, rem = read_log(res["logs"]["pushes"]), read_log(res["logs"]["pushes_remanent"])
    # same voltages and forces; at rest before the first push the remanent log is offset by the
    # remanence (measured 4.3 / -2.9 um for the excursion to +4 / -3 V), the demagnetised one is not
    np.testing.assert_array_equal(demag.U, rem.U)
    first = demag.t < 0.04
    assert np.all(np.abs(np.mean(demag.delta[first], axis=0)) < 0.05)
    assert np.all(np.abs(np.mean(rem.delta[first], axis=0)) > 1.0)


def test_the_demagnetising_profile_removes_the_lab_plants_remanence():
    """The lab plant (continuous Preisach, creep: outside every model class) left remanent by an
    excursion, then the demagnetising profile: its displacement at rest falls to < 5 % of the remanence
    (the last cycle's small loop and the creep still settling; measured 1-2 %)."""
    from piezo_uio.identification.excitation import demagnetise_profile
    from piezo_uio.sim.labsim import remanent_history

    plant = LabPlant()
    Ts = plant.sample_time
    hist = remanent_history(Ts)
    rest = np.zeros((int(0.1 / Ts), 2))
    remanent = plant.simulate(rest, history=hist)["delta_true"].mean(axis=0)
    d = demagnetise_profile(Ts, amplitude=7.0)
    both = np.column_stack([d, d])
    after = plant.simulate(rest, history=np.r_[hist, both])["delta_true"].mean(axis=0)
    assert np.all(np.abs(remanent) > 1.0)
    assert np.all(np.abs(after) < 0.05 * np.abs(remanent)), (remanent, after)
