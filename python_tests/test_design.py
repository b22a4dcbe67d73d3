"""Observer design (design.py), its independent reference (observer_reference.py) and the targets."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from piezo_uio.errors import DesignError, ModelError
from piezo_uio.model.loader import load_model
from piezo_uio.model.model import Transfer
from piezo_uio.model.realization import discretize
from piezo_uio.observer.design import design_observer
from piezo_uio.observer.figures import steady_state_gain
from piezo_uio.observer.file import METHODS, load_observer
from piezo_uio.observer.force_filter import force_filter
from piezo_uio.observer.report import format_design_report
from piezo_uio.observer.structure import continuous_invariant_zeros, invariant_zeros, invariant_zeros_pencil
from piezo_uio.reference.observer import ReferenceObserver
from piezo_uio.reference.runtime_form import run_runtime_form
from piezo_uio.sim.scenarios import (
    TARGETS,
    evaluate_targets,
    fig5_null_force,
    metrics,
    mismatched_model,
    simulate_lab,
)
from sizes import n_samples

# every variant the design offers, for the properties that must hold for all of them
VARIANTS = [
    {"method": "uio"},
    {"method": "uio", "poles": (0.3, 0.6)},
    {"method": "uio", "tau_f": 5e-5},  # the paper's literal Eq. 12, tau_f = Ts
    {"method": "uio", "poles": (0.3, 0.6), "feedback": "filtered", "tau_f": 5e-5},
    {"method": "inverse"},
    {"method": "inverse", "filter_order": 2, "filter_kind": "lowpass", "bandwidth": 60.0},
    {"method": "kalman"},
    {"method": "kalman", "force_model": "random_walk", "bandwidth": 40.0},
]


def _id(kw):
    return ",".join(f"{k}={v}" for k, v in kw.items())


@pytest.fixture(scope="module")
def paper():
    return load_model("paper")


@pytest.fixture(scope="module")
def observers(paper):
    return {_id(kw): design_observer(paper, **kw) for kw in VARIANTS}


# --------------------------------------------------------------------------------------------------
# Checks that refuse a design


def test_refuses_a_non_minimum_phase_force_path(paper):
    # flip D_yy's numerator zero at -4000 rad/s into the right half-plane (DC gain kept at 1)
    num = paper.dynamics["yy"].num
    z = np.roots(num)
    z2 = np.where(np.abs(z + 4000) < 100, -z, z)
    n2 = np.real(np.poly(z2)) * num[0]
    n2 = n2 * num[-1] / n2[-1]
    bad = dataclasses.replace(paper, dynamics={**paper.dynamics, "yy": Transfer(n2, paper.dynamics["yy"].den)})
    d = discretize(bad)
    zeros = invariant_zeros(d.Ad, d.BF, d.C)
    outside = zeros[np.abs(zeros) >= 1]
    assert outside.size == 1  # the flipped zero, near exp(+4000 Ts) = 1.22
    assert abs(outside[0] - math.exp(4000 * 5e-5)) < 0.01
    for method in ("uio", "inverse"):  # strong detectability: the inverse-dynamics methods only
        with pytest.raises(DesignError, match="not strongly detectable") as exc:
            design_observer(bad, method=method)
        assert f"{outside[0].real:.6g}" in str(exc.value)  # the message names the zero
        # ... and what works instead, checked (issue 12)
        assert "`design --method kalman` works on this model (checked" in str(exc.value)
    # the Kalman filter needs only a detectable augmented pair: designed, stable, unit DC gain
    kal = design_observer(bad, method="kalman")
    assert kal.report["stable"] and kal.report["strongly_detectable"] is False
    assert kal.report["steady_state_gain_error"] < 1e-9  # integrated random walk: exact DC
    assert "not strongly detectable" in kal.report["note"]
    # the default method (auto) falls back to it and says why
    auto = design_observer(bad)
    assert auto.method == "kalman" and "not strongly detectable" in auto.report["method_choice"]
    assert design_observer(paper).method == "uio"  # strongly detectable: the paper's UIO


def test_refuses_rank_deficient_cbf(paper):
    # s_yy = s_yz = 0: y does not depend on the force at all, C BF has a zero row
    bad = dataclasses.replace(paper, compliance=np.array([[0.0, 0.0], [0.02, 1.0]]))
    for method in METHODS:
        with pytest.raises(DesignError, match="rank deficient"):
            design_observer(bad, method=method)


def test_refuses_unstable_observer_unless_allowed(paper):
    # the paper's literal loop (the filtered force fed back into the state observer) with a 40 Hz
    # ramp filter and K = 0 is unstable: the check must catch it and give the spectral radius
    kw = {"feedback": "filtered", "filter_order": 3, "filter_kind": "ramp", "bandwidth": 40.0}
    with pytest.raises(DesignError, match="unstable: spectral radius"):
        design_observer(paper, **kw)
    obs = design_observer(paper, allow_unstable=True, **kw)
    assert obs.report["stable"] is False and obs.report["spectral_radius"] > 1
    assert "UNSTABLE" in format_design_report(obs.report)


def test_bad_arguments(paper):
    with pytest.raises(DesignError, match="method"):
        design_observer(paper, method="luenberger")
    with pytest.raises(DesignError, match="noise_rms"):
        design_observer(paper, noise_rms=0.0)
    with pytest.raises(DesignError, match="poles"):
        design_observer(paper, poles=(1.2, 0.0))
    with pytest.raises(DesignError, match="poles"):
        design_observer(paper, method="inverse", poles=(0.1, 0.1))
    with pytest.raises(DesignError, match="ramp"):
        design_observer(paper, filter_order=1, filter_kind="ramp")


# --------------------------------------------------------------------------------------------------
# Structure of the design


def test_invariant_zeros_three_ways(paper):
    d = discretize(paper)
    z = np.sort_complex(invariant_zeros(d.Ad, d.BF, d.C))
    zp = np.sort_complex(invariant_zeros_pencil(d.Ad, d.BF, d.C))
    assert z.size == 10 and zp.size == 10  # n - 2: relative degree one on both outputs
    # 1e-9: two algorithms (reduced eigenproblem, QZ on the Rosenbrock pencil) in double
    for q in z:
        assert np.min(np.abs(zp - q)) < 1e-9
    # ZOH maps zeros only approximately: the slow continuous zeros (|s Ts| < 0.3) land within
    # 1e-4 of exp(s Ts) (1.6e-5 measured); the fast ones (-4.5e4, -6e4 rad/s) have no close image
    zc = continuous_invariant_zeros(paper)
    for s in zc[np.abs(zc * d.Ts) < 0.3]:
        assert np.min(np.abs(z - np.exp(s * d.Ts))) < 1e-4
    assert np.all(np.abs(z) < 1)


def test_output_injection_places_the_two_free_poles(paper):
    d = discretize(paper)
    obs = design_observer(paper, poles=(0.3, 0.6))
    K = obs.gains["K"]
    M = obs.gains["M"]
    P = np.eye(d.n) - d.BF @ M @ d.C
    err = np.linalg.eigvals(P @ d.Ad - K @ d.C)
    expected = np.concatenate([invariant_zeros(d.Ad, d.BF, d.C), [0.3, 0.6]])
    # 1e-9: eigenvalues of a 12x12 matrix whose lightly damped pairs are well separated
    for q in expected:
        assert np.min(np.abs(err - q)) < 1e-9
    # named gains of Eq. 11
    np.testing.assert_allclose(obs.gains["H2"], d.Ts * M, rtol=1e-15)
    np.testing.assert_allclose(obs.gains["G1"], -M @ d.C @ d.Ad, rtol=1e-14)
    assert np.all(obs.gains["G2"] == 0)


@pytest.mark.parametrize("kw", VARIANTS, ids=_id)
def test_steady_state_gain_is_identity(paper, observers, kw):
    obs = observers[_id(kw)]
    ssF, ssg = steady_state_gain(obs, discretize(paper))
    # 1e-9 (issue 3): solves with (I - Ao), cond ~ 1/(1 - 0.99875) = 800, in double
    assert np.max(np.abs(ssF - np.eye(2))) < 1e-9
    assert np.max(np.abs(ssg)) < 1e-9  # the known input g does not leak into the force
    assert obs.report["steady_state_gain_error"] < 1e-9
    assert obs.report["stable"] and obs.report["spectral_radius"] < 1


def test_report_figures(paper, observers):
    obs = observers[_id({"method": "uio"})]
    rep = obs.report
    # the force path of the inverse-dynamics observers is the filter times one sample of delay, so
    # the -3 dB bandwidth is the filter's: 40 Hz within 0.5 % (ZOH of the prototype at 50 us)
    assert rep["force_bandwidth_hz"] == pytest.approx([40.0, 40.0], rel=5e-3)
    assert len(rep["observer_poles"]) == obs.nw and len(rep["invariant_zeros"]) == 10
    kal = observers[_id({"method": "kalman"})].report
    assert kal["force_bandwidth_hz"] == pytest.approx([25.0, 25.0], rel=2e-3)  # tuned to 0.1 %
    lit = observers[_id({"method": "uio", "tau_f": 5e-5})]
    assert lit.gains["filter"]["tau"] == 5e-5 and lit.gains["filter"]["order"] == 1
    # the literal tau_f = Ts barely filters: the raw inverse noise, > 0.3 mN RMS at 5 nm
    assert min(lit.report["expected_force_noise_rms_mN"]) > 0.3
    text = format_design_report(rep)
    assert "invariant zeros" in text and "force-noise gain" in text


def test_noise_gain_matches_a_simulation(paper, observers):
    obs = observers[_id({"method": "uio"})]
    rng = np.random.default_rng(7)
    N = 200_000
    noise = rng.standard_normal((N, 2))
    out = run_runtime_form(obs, noise, np.zeros((N, 4)))
    rms = np.sqrt(np.mean(out["F_hat"][20_000:] ** 2, axis=0))
    gain = np.asarray(obs.report["force_noise_gain_mN_per_nm"]) * 1000.0  # per um of noise
    # 5 %: the estimate's correlation time is ~10 ms (200 samples), so 180k samples give ~900
    # independent ones, a relative standard error of the RMS of ~2.4 %
    np.testing.assert_allclose(rms, gain, rtol=0.05)


def test_k_does_not_change_the_force_estimate(paper, observers):
    # design.py module doc: the innovation of the native UIO is identically zero, so K only places
    # two modes that are never excited; UIO and open-loop inverse give the same estimates
    sc = fig5_null_force(paper.sample_time, duration=0.3)
    lab = simulate_lab(mismatched_model(paper), sc, observer_model=paper)
    a = run_runtime_form(observers[_id({"method": "uio", "poles": (0.3, 0.6)})], lab["delta"], lab["g"])
    b = run_runtime_form(observers[_id({"method": "inverse"})], lab["delta"], lab["g"])
    scale = np.max(np.abs(b["F_hat"]))
    assert np.max(np.abs(a["F_hat"] - b["F_hat"])) < 1e-9 * max(scale, 1.0)  # rounding only


# --------------------------------------------------------------------------------------------------
# Behaviour


@pytest.mark.parametrize("method", METHODS)
def test_converges_to_a_constant_force(paper, method):
    obs = design_observer(paper, method=method)
    Ts = paper.sample_time
    N = int(0.5 / Ts)
    F0 = np.array([3.0, -2.0])
    sc = {"U": np.tile([2.0, -1.0], (N, 1)), "F": np.tile(F0, (N, 1)), "step_times": []}
    lab = simulate_lab(paper, sc, noise_rms=0.005, seed=3)
    out = run_runtime_form(obs, lab["delta"], lab["g"])
    tail = out["F_hat"][int(0.4 / Ts):]  # after 10 time constants of the slowest mode (40 ms)
    sigma = np.asarray(obs.report["expected_force_noise_rms_mN"])
    # 6 sigma of the estimate's noise (exact from the Lyapunov equation) over 2000 correlated
    # samples; any bias would be far larger than this (< 0.005 mN)
    assert np.all(np.max(np.abs(tail - F0), axis=0) < 6 * sigma)


@pytest.mark.parametrize("kw", VARIANTS, ids=_id)
def test_reference_equals_runtime(paper, observers, kw):
    obs = observers[_id(kw)]
    # 1e5 for uio (K != 0) and kalman, 2e4 for the others (pytest --full; 1e4 and 6000 in the quick run:
    # 0.3 s, a voltage step on each axis, and the defects below)
    N = n_samples() if kw in (VARIANTS[1], VARIANTS[6]) else n_samples(20_000, 6_000)
    Ts = paper.sample_time
    rng = np.random.default_rng(11)
    sc = fig5_null_force(Ts, duration=N * Ts)
    sc["F"] = np.cumsum(rng.standard_normal((N, 2)), axis=0) * 0.02
    lab = simulate_lab(mismatched_model(paper), sc, observer_model=paper, seed=5)
    delta, g = lab["delta"].copy(), lab["g"].copy()
    delta[1000, 0] = np.nan
    delta[1001:1005] = np.inf
    g[2000, 1] = np.nan
    g[3000:3050] = -np.inf
    a = run_runtime_form(obs, delta, g)
    b = ReferenceObserver(obs).run(delta, g)
    for key in ("F_hat", "delta_hat", "x_hat"):
        scale = np.max(np.abs(b[key]))
        # 1e-10 relative (issue 3): the two compute the same recursion in different groupings;
        # measured 1e-13..3e-13
        assert np.max(np.abs(a[key] - b[key])) <= 1e-10 * scale, key
    np.testing.assert_array_equal(a["delta_replaced"], b["delta_replaced"])
    np.testing.assert_array_equal(a["g_held"], b["g_held"])
    assert a["delta_replaced"].sum() == 5 and a["g_held"].sum() == 51
    assert np.all(np.isfinite(a["F_hat"]))


def test_missing_samples_are_predicted_and_recover(paper, observers):
    obs = observers[_id({"method": "uio"})]
    Ts = paper.sample_time
    N = int(0.3 / Ts)
    F0 = np.array([1.0, 2.0])
    sc = {"U": np.zeros((N, 2)), "F": np.tile(F0, (N, 1)), "step_times": []}
    lab = simulate_lab(paper, sc, noise_rms=1e-9, seed=1)
    delta = lab["delta"].copy()
    delta[int(0.2 / Ts):int(0.2 / Ts) + 20] = np.nan  # 1 ms sensor drop-out
    out = run_runtime_form(obs, delta, lab["g"])
    # during the gap the force is held at its last estimate: no jump beyond noise (1e-6 mN at
    # 1e-9 um noise) ...
    k0 = int(0.2 / Ts)
    assert np.max(np.abs(out["F_hat"][k0:k0 + 20] - out["F_hat"][k0 - 1])) < 1e-3
    # ... and the estimate is back on F0 once the filter has settled (20 ms after the gap)
    assert np.max(np.abs(out["F_hat"][int(0.25 / Ts):] - F0)) < 1e-3


# --------------------------------------------------------------------------------------------------
# Observer file


@pytest.mark.parametrize("method", METHODS)
def test_observer_file_round_trip(paper, observers, tmp_path, method):
    obs = observers[_id({"method": method})]
    path = tmp_path / "obs.json"
    obs.save(path)
    d = json.loads(path.read_text())
    assert d["format"] == "piezo_uio.observer" and d["version"] == 1 and d["method"] == method
    back = load_observer(path)
    for k in ("Ao", "Bo", "Co", "Do", "Cp", "Dp"):
        np.testing.assert_array_equal(getattr(back, k), getattr(obs, k))  # JSON keeps float64 exactly
    assert back.model == paper
    assert back.report["force_bandwidth_hz"] == obs.report["force_bandwidth_hz"]
    N = 2000
    rng = np.random.default_rng(2)
    delta, g = rng.standard_normal((N, 2)), rng.standard_normal((N, 4))
    np.testing.assert_array_equal(ReferenceObserver(path).run(delta, g)["F_hat"],
                                  ReferenceObserver(obs).run(delta, g)["F_hat"])
    assert not list(tmp_path.glob(".observer-*"))  # no temporary file left behind


def _mutations():
    def drop(d, *path):
        for p in path[:-1]:
            d = d[p]
        del d[path[-1]]

    def setv(d, value, *path):
        for p in path[:-1]:
            d = d[p]
        d[path[-1]] = value

    return [
        ("runtime", ModelError, lambda d: drop(d, "runtime")),
        ("'Ao'", ModelError, lambda d: drop(d, "runtime", "Ao")),
        ("'Bo'", ModelError, lambda d: setv(d, [r[:5] for r in d["runtime"]["Bo"]], "runtime", "Bo")),
        ("'Co'", ModelError, lambda d: d["runtime"]["Co"][0].__setitem__(0, float("nan"))),
        ("'Ao'", DesignError, lambda d: setv(d, (1.01 * np.asarray(d["runtime"]["Ao"])).tolist(), "runtime", "Ao")),
        ("'format'", ModelError, lambda d: setv(d, "piezo_uio.model", "format")),
        ("'method'", ModelError, lambda d: setv(d, "magic", "method")),
        ("'gains.H1'", ModelError, lambda d: drop(d, "gains", "H1")),
        ("'gains.filter.Af'", ModelError, lambda d: setv(d, [[1.0]], "gains", "filter", "Af")),
    ]


@pytest.mark.parametrize("key,exc,mutate", _mutations(), ids=lambda v: v if isinstance(v, str) else "")
def test_bad_observer_files_are_rejected(paper, observers, tmp_path, key, exc, mutate):
    obs = observers[_id({"method": "uio"})]
    d = obs.to_dict()
    d = json.loads(json.dumps(d))
    mutate(d)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d))  # NaN written as the NaN literal, which json accepts
    with pytest.raises(exc, match=key.replace("'", "'?").replace(".", r"\.")) as err:
        load_observer(path)
    assert str(path) in str(err.value)
    bad = tmp_path / "broken.json"
    bad.write_text("{\n  \"format\": ")
    with pytest.raises(ModelError, match="line 2"):
        load_observer(bad)


# --------------------------------------------------------------------------------------------------
# Targets of issue 3 (the demo's experiments; not timed)


@pytest.mark.parametrize("method", METHODS)
def test_targets_default_designs(paper, observers, method):
    res = evaluate_targets(paper, observers[_id({"method": method})], noise_rms=0.005, seed=0)
    for j, plant in enumerate(("exact", "mismatched")):
        assert max(res[plant]["null_force"]["max"]) <= TARGETS["null_force_max"][j], (plant, res[plant])
        assert max(res[plant]["tracking"]["rms"]) <= TARGETS["tracking_rms"][j], (plant, res[plant])
    assert res["pass"]


def test_filter_prototypes():
    Ts = 5e-5
    for order, kind in ((1, "lowpass"), (2, "lowpass"), (3, "ramp"), (4, "ramp")):
        f = force_filter(Ts, order=order, kind=kind, bandwidth=40.0)
        A, B, C, D = f["Af"], f["Bf"], f["Cf"], f["Df"]
        dc = (C @ np.linalg.solve(np.eye(order) - A, B) + D)[0, 0]
        assert abs(dc - 1) < 1e-12  # ZOH keeps the unit DC gain exactly (rounding only)
        z = np.exp(2j * np.pi * 40.0 * Ts)
        mag = abs((C @ np.linalg.solve(z * np.eye(order) - A, B) + D)[0, 0])
        assert mag == pytest.approx(1 / math.sqrt(2), rel=5e-3)  # -3 dB at 40 Hz (ZOH at 50 us)
    # Eq. 12 with tau_f = Ts: y[k] = e^-1 y[k-1] + (1 - e^-1) r[k]
    f = force_filter(Ts, order=1, tau=Ts)
    assert f["Af"][0, 0] == pytest.approx(math.exp(-1), rel=1e-14)
    assert f["Df"][0, 0] == pytest.approx(1 - math.exp(-1), rel=1e-14)


# --------------------------------------------------------------------------------------------------
# Scenarios


def test_mismatched_model(paper):
    mm = mismatched_model(paper)
    for key in ("yy", "yz", "zy", "zz"):
        p0, p1 = np.roots(paper.dynamics[key].den), np.roots(mm.dynamics[key].den)
        c0, c1 = p0[p0.imag > 0][0], p1[p1.imag > 0][0]
        # 1e-9: np.roots of a monic cubic rebuilt from its roots (relative to |p| ~ 3e3)
        assert abs(c1) == pytest.approx(1.01 * abs(c0), rel=1e-9)
        assert -c1.real / abs(c1) == pytest.approx(1.3 * -c0.real / abs(c0), rel=1e-9)
        r0, r1 = p0[p0.imag == 0], p1[np.abs(p1.imag) < 1e-9 * np.abs(p1)]
        assert r1.real == pytest.approx(r0.real, rel=1e-9)
        np.testing.assert_allclose(np.roots(mm.dynamics[key].num), np.roots(paper.dynamics[key].num), rtol=1e-9)
        assert mm.dynamics[key].dc_gain == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_array_equal(mm.compliance, paper.compliance)


def test_simulate_lab_matches_the_reference_plant(paper):
    from piezo_uio.reference.plant import ReferencePlant

    Ts = paper.sample_time
    sc = fig5_null_force(Ts, duration=0.4)
    rng = np.random.default_rng(4)
    sc["F"] = np.cumsum(rng.standard_normal(sc["F"].shape), axis=0) * 0.01
    for model in (paper, mismatched_model(paper)):
        lab = simulate_lab(model, sc, noise_rms=0.005, seed=9)
        ref = ReferencePlant(model).simulate(sc["U"], sc["F"])
        # 1e-11 relative: the compiled plant (its own realisation, exact ZOH) against the reference's
        # ZOH blocks; measured 2e-14 and 6e-14
        assert np.max(np.abs(lab["delta_clean"] - ref)) < 1e-11 * np.max(np.abs(ref))
        # g: the numpy operators against the reference PI, the same hysterons summed in another
        # order: rounding only (measured 7e-15 um on a 30 um signal)
        np.testing.assert_allclose(lab["g"], ReferencePlant(model).gamma(sc["U"]), rtol=0, atol=1e-12)
        noise = lab["delta"] - lab["delta_clean"]
        assert np.std(noise) == pytest.approx(0.005, rel=0.02)  # 27k samples: 0.4 % standard error


def test_metrics_exclusion_window():
    t = np.arange(1000) * 1e-3
    F = np.zeros((1000, 2))
    Fh = np.zeros((1000, 2))
    Fh[105, 0] = 1.0  # inside the 30 ms after the step at 0.1 s
    Fh[200, 1] = 0.5  # outside
    m = metrics(t, F, Fh, [0.1])
    assert m["max"] == [1.0, 0.5] and m["max_excluding"] == [0.0, 0.5]
    assert m["rms"][0] == pytest.approx(math.sqrt(1 / 1000))


# --------------------------------------------------------------------------------------------------
# issue 12: what each method needs, refusals that name what works


def _non_minimum_phase(paper):
    num = paper.dynamics["yy"].num
    z = np.roots(num)
    z2 = np.where(np.abs(z + 4000) < 100, -z, z)
    n2 = np.real(np.poly(z2)) * num[0]
    n2 = n2 * num[-1] / n2[-1]
    return dataclasses.replace(paper, dynamics={**paper.dynamics, "yy": Transfer(n2, paper.dynamics["yy"].den)})


def test_kalman_needs_a_detectable_augmented_pair():
    from piezo_uio.observer.structure import check_detectable

    Aa = np.diag([1.0, 0.5, 0.9])
    check_detectable(Aa, np.array([[1.0, 0.0, 0.0]]))  # the unit mode is seen; the others are stable
    with pytest.raises(DesignError, match="not detectable: mode"):
        check_detectable(Aa, np.array([[0.0, 1.0, 1.0]]))  # the random-walk mode is not seen


def test_refusal_names_the_identify_options_that_work(paper):
    bad = _non_minimum_phase(paper)
    sel = {"candidates": [
        {"order": 3, "method": "oe", "invertible": False, "max_zero_abs": 1.12, "fit_pct": 96.0},
        {"order": 4, "method": "armax", "invertible": True, "max_zero_abs": 0.9984, "fit_pct": 95.3},
    ]}
    bad = dataclasses.replace(bad, metadata={**dict(bad.metadata or {}), "identification": {"selection": sel}})
    with pytest.raises(DesignError) as exc:
        design_observer(bad, method="inverse")
    msg = str(exc.value)
    assert "asked: inverse" in msg
    assert "`identify --order 4 --method armax` (max |zero| 0.9984, fit 95.30 %)" in msg
    assert "--order 3 --method oe" not in msg  # a candidate that is not invertible is not offered
    assert "`design --method kalman` works on this model (checked" in msg
