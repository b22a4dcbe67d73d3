"""The compiled core (C++ through the bindings) against the independent numpy/scipy reference, step for
step. The reference is the source of truth; tolerances are stated with their reason."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_uio import _core
from piezo_uio.model.loader import load_model
from piezo_uio.model.model import TRANSFERS
from piezo_uio.reference.plant import ReferencePI, ReferencePlant
from piezo_uio.runtime.plant import STATUS_FORCE_HELD, STATUS_VOLTAGE_HELD, Plant
from sizes import n_samples

N = n_samples()  # issue 2: >= 1e5 samples (pytest --full; 1e4 in the quick run)


def _rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """Largest error relative to the signal's range (a relative error per sample is meaningless at
    the zero crossings)."""
    scale = max(np.max(np.abs(b)), 1e-300)
    return float(np.max(np.abs(a - b)) / scale)


def _inputs(kind: str, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) * 5e-5
    if kind == "steps":
        levels = rng.uniform(-8, 8, size=(n // 4000 + 1, 2))
        U = np.repeat(levels, 4000, axis=0)[:n]
        F = np.repeat(rng.uniform(-10, 10, size=(n // 5000 + 1, 2)), 5000, axis=0)[:n]
    elif kind == "sines":
        U = np.column_stack([9 * np.sin(2 * np.pi * 3 * t), 7 * np.sin(2 * np.pi * 1.3 * t + 1)])
        F = np.column_stack([5 * np.sin(2 * np.pi * 2 * t), 4 * np.cos(2 * np.pi * 0.7 * t)])
    else:  # random: band-limited random walks with reversals at every scale
        U = np.clip(np.cumsum(rng.normal(0, 0.05, size=(n, 2)), axis=0), -10, 10)
        F = np.cumsum(rng.normal(0, 0.02, size=(n, 2)), axis=0)
    return U, F


@pytest.fixture(scope="module")
def paper():
    return load_model("paper")


@pytest.mark.parametrize("key", TRANSFERS)
def test_pi_matches_reference(paper, key):
    rng = np.random.default_rng(1)
    u = np.clip(np.cumsum(rng.normal(0, 0.1, N)), -10, 10)
    p = paper.hysteresis[key]
    cpp = _core.PrandtlIshlinskii(p.thresholds, p.weights).run(u)
    ref = ReferencePI(p.thresholds, p.weights).run(u)
    # 1e-13 of the range: the same max/min recursion, sums of 15 terms in another order.
    assert _rel_err(cpp, ref) <= 1e-13


@pytest.mark.parametrize("key", TRANSFERS)
def test_inverse_pi_matches_reference_and_round_trips(paper, key):
    p = paper.hysteresis[key]
    inv_cpp = _core.PrandtlIshlinskii(p.thresholds, p.weights).inverse()
    inv_ref = ReferencePI(p.thresholds, p.weights).inverse()
    # Parameters from the same closed-form (Kuhnen) formulas: rounding only.
    np.testing.assert_allclose(inv_cpp.thresholds, inv_ref.thresholds, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(inv_cpp.weights, inv_ref.weights, rtol=1e-12, atol=1e-15)
    rng = np.random.default_rng(2)
    u = np.clip(np.cumsum(rng.normal(0, 0.1, N)), -10, 10)
    y = _core.PrandtlIshlinskii(p.thresholds, p.weights).run(u)
    assert np.max(np.abs(inv_cpp.run(y) - u)) <= 1e-9  # issue 2: round trip within 1e-9 V


def test_inverse_pi_free_function():
    inv = _core.InversePrandtlIshlinskii([0.0, 1.0, 2.0], [1.0, 0.5, 0.2])
    np.testing.assert_allclose(inv.weights, [1.0, -1 / 3, -0.2 / (1.7 * 1.5)], rtol=1e-15)
    with pytest.raises(ValueError, match="not invertible"):
        _core.InversePrandtlIshlinskii([0.5, 1.0], [1.0, 1.0])


def test_pi_rejects_bad_parameters():
    with pytest.raises(ValueError, match="thresholds"):
        _core.PrandtlIshlinskii([0.0, 2.0, 1.0], [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="non-finite"):
        _core.PrandtlIshlinskii([0.0, 1.0], [1.0, np.nan])
    with pytest.raises(ValueError, match="size"):
        _core.PrandtlIshlinskii([0.0, 1.0], [1.0])


@pytest.mark.parametrize("kind", ["steps", "sines", "random"])
def test_plant_matches_reference_step_for_step(paper, kind):
    rng = np.random.default_rng({"steps": 3, "sines": 4, "random": 5}[kind])
    U, F = _inputs(kind, N, rng)
    cpp = Plant(paper).simulate(U, F)
    ref = ReferencePlant(paper).simulate(U, F)
    for axis in range(2):
        # issue 2: <= 1e-12 relative in double (both are exact-ZOH recursions of the same model through
        # different realisations; the difference is rounding, amplified by the lightly damped modes).
        assert _rel_err(cpp[:, axis], ref[:, axis]) <= 1e-12, (kind, axis)


def test_plant_float_build_within_tolerance(paper):
    rng = np.random.default_rng(6)
    U, F = _inputs("random", N, rng)
    dbl = Plant(paper).simulate(U, F)
    flt = Plant(paper, scalar="float").simulate(U, F)
    # float: 2^-24 = 6e-8 per operation; the resonant modes (Q ~ 100) accumulate ~100 roundings of
    # the state: 2e-5 of the range.
    assert _rel_err(flt, dbl) <= 2e-5


def test_plant_state_carries_over_between_calls(paper):
    rng = np.random.default_rng(7)
    U, F = _inputs("sines", 20_000, rng)
    whole = Plant(paper).simulate(U, F)
    p = Plant(paper)
    parts = np.vstack([p.simulate(U[:7000], F[:7000]), p.simulate(U[7000:], F[7000:])])
    np.testing.assert_array_equal(parts, whole)  # same operations in the same order: bit for bit


def test_plant_step_reports_held_inputs(paper):
    p = Plant(paper)
    p.step(1.0, 2.0, 0.5, 0.25)
    assert p.step(1.0, 2.0, 0.5, 0.25)[2] == 0
    assert p.step(1.0, 2.0, float("nan"), 0.25)[2] == STATUS_FORCE_HELD
    assert p.step(float("inf"), 2.0, 0.5, 0.25)[2] == STATUS_VOLTAGE_HELD


def test_plant_rejects_bad_shapes(paper):
    p = Plant(paper)
    with pytest.raises(ValueError, match=r"U: expected an array of shape \(N, 2\)"):
        p.simulate(np.zeros((10, 3)))
    with pytest.raises(ValueError, match=r"F: expected an array of shape \(10, 2\)"):
        p.simulate(np.zeros((10, 2)), np.zeros((9, 2)))
