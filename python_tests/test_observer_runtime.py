"""The C++ observer runtime against the independent numpy observer reference (equation by equation with
the named gains), step for step; the float build; non-finite samples."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_uio.model.loader import load_model
from piezo_uio.observer.design import design_observer
from piezo_uio.reference.observer import ReferenceObserver
from piezo_uio.reference.plant import ReferencePlant
from piezo_uio.runtime.plant import STATUS_MEASUREMENT_PREDICTED, STATUS_VOLTAGE_HELD, Estimator, Plant
from piezo_uio.sim import scenarios
from sizes import n_samples

N = n_samples()  # issue 3: >= 1e5 samples (pytest --full; 1e4 in the quick run)
METHODS = ("uio", "inverse", "kalman")


@pytest.fixture(scope="module")
def paper():
    return load_model("paper")


@pytest.fixture(scope="module")
def lab(paper):
    """N samples (1e5 under pytest --full) of voltage steps, sines and pushes on both axes, 5 nm noise (mismatched plant)."""
    rng = np.random.default_rng(11)
    t = np.arange(N) * paper.sample_time
    U = np.column_stack([np.repeat(rng.uniform(-6, 6, N // 4000 + 1), 4000)[:N] + 2 * np.sin(2 * np.pi * 3 * t),
                         np.repeat(rng.uniform(-6, 6, N // 3000 + 1), 3000)[:N]])
    F = np.column_stack([8 * np.clip(np.sin(2 * np.pi * 0.8 * t), 0, None), 5 * np.clip(np.cos(2 * np.pi * 0.5 * t), 0, None)])
    delta = Plant(scenarios.mismatched_model(paper)).simulate(U, F) + 0.005 * rng.standard_normal((N, 2))
    return {"t": t, "U": U, "F": F, "delta": delta, "g": ReferencePlant(paper).gamma(U)}


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


@pytest.mark.parametrize("method", METHODS)
def test_cpp_observer_matches_reference_step_for_step(paper, lab, method):
    obs = design_observer(paper, method=method)
    cpp = Estimator(obs, paper).run(lab["U"], lab["delta"])
    ref = ReferenceObserver(obs).run(lab["delta"], lab["g"])
    # issue 3: <= 1e-10 relative (of each signal's range) in double over 1e5 samples. Both compute the
    # same linear recursion, through different arrangements (folded runtime matrices vs named gains).
    assert _rel(cpp.F_hat, ref["F_hat"]) <= 1e-10
    assert _rel(cpp.delta_hat, ref["delta_hat"]) <= 1e-10
    assert _rel(cpp.x_hat, ref["x_hat"]) <= 1e-10
    assert np.all(cpp.status == 0)


@pytest.mark.parametrize("method", METHODS)
def test_float_build_within_tolerance(paper, lab, method):
    obs = design_observer(paper, method=method)
    dbl = Estimator(obs, paper).run(lab["U"], lab["delta"]).F_hat
    flt = Estimator(obs, paper, scalar="float").run(lab["U"], lab["delta"]).F_hat
    # float: 6e-8 relative per operation on a recursion whose slowest modes (the lightly damped
    # invariant zeros, the filter) keep ~1e3 samples of memory: 1e-3 mN is the embedded contract of
    # issue 6; measured here on 1e5 samples of a 10 mN-range scenario.
    assert np.max(np.abs(flt - dbl)) <= 1e-3


@pytest.mark.parametrize("method", METHODS)
def test_nan_gap_is_survived_and_recovers_within_50ms(paper, method):
    """A run of non-finite samples (sensor dropout, 10 ms) in the middle of a push: the status flags
    it, the estimate stays finite, and 50 ms after the gap it agrees with the undisturbed run."""
    Ts = paper.sample_time
    exp = scenarios.fig6_pushes(Ts)
    lab = scenarios.simulate_lab(paper, exp, noise_rms=0.005, seed=3)
    obs = design_observer(paper, method=method)
    clean = Estimator(obs, paper).run(exp["U"], lab["delta"]).F_hat
    k0, k1 = int(0.30 / Ts), int(0.31 / Ts)
    delta = lab["delta"].copy()
    U = exp["U"].copy()
    delta[k0:k1, 0] = np.nan
    delta[k0 + 50:k0 + 60, 1] = np.inf
    U[k0 + 20:k0 + 40, 1] = np.nan
    res = Estimator(obs, paper).run(U, delta)
    assert np.all(np.isfinite(res.F_hat))
    assert np.all(res.status[k0:k1] & STATUS_MEASUREMENT_PREDICTED)
    assert np.all(res.status[k0 + 20:k0 + 40] & STATUS_VOLTAGE_HELD)
    assert np.all(res.status[:k0] == 0) and np.all(res.status[k1:] == 0)
    after = k1 + int(0.050 / Ts)
    # 0.05 mN: the noise floor of the estimate is ~1e-3 mN RMS; what is left after 50 ms is the decay
    # of the error injected by the gap.
    assert np.max(np.abs(res.F_hat[after:] - clean[after:])) <= 0.05


def test_estimator_rejects_bad_shapes(paper):
    est = Estimator(design_observer(paper), paper)
    with pytest.raises(ValueError, match=r"delta: expected an array of shape \(10, 2\)"):
        est.run(np.zeros((10, 2)), np.zeros((11, 2)))
