"""The compiled front end (piezo_uio._core.Hysteresis, the C++ operators of the runtime observer, the C
API and the firmware) against the numpy reference (piezo_uio.hysteresis), both written from
docs/hysteresis.md independently: every kind (preisach or everett on yy and zz), with and without
creep, the Preisach linear term, non-finite voltages, 1e5 samples; everett also with its memory full
and on a unipolar grid.

Tolerance 1e-10 um (the issue's bound): the two differ only in summation order (prefix sums of the
Preisach rows, the creep recursion written as z += b (h - z)), ~1e-14 of outputs of ~20 um."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_uio.hysteresis.front_end import FrontEnd
from piezo_uio.runtime.front_end import core_front_end
from sizes import n_samples

TS = 5e-5
N = n_samples(100_000, 20_000)  # 1e5 under pytest --full, 2e4 quick (over 1e4, yz moves by < 0.5)


def _voltages(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(N) * TS
    walk = np.cumsum(rng.normal(0, 0.05, (N, 2)), axis=0)
    U = 7 * np.sin(2 * np.pi * np.array([0.7, 1.3]) * t[:, None]) * np.exp(-t[:, None] / 3) + walk
    U[N // 3: N // 3 + 2000] = [6.0, -4.0]  # held steps (creep)
    U[rng.integers(0, N, 30), rng.integers(0, 2, 30)] = np.nan
    U[rng.integers(0, N, 5), 0] = np.inf
    return U


def _spec(with_creep: bool, cells: str = "preisach") -> dict:
    rng = np.random.default_rng(3)
    n = 18
    edges = np.linspace(-9.0, 9.5, n + 1)  # no centre at 0
    w = rng.uniform(0.0, 0.08, n * (n + 1) // 2)
    r = np.linspace(0, 8, 12)
    creep = {"time_constants": [0.01, 0.1, 1.0], "gains": [0.02, -0.01, 0.04]} if with_creep else None
    s = {
        "yy": {"kind": cells, "edges": edges.tolist(), "weights": w.tolist(), "linear": 4.1},
        "yz": {"kind": "pi", "thresholds": r.tolist(), "weights": (-0.03 * np.exp(-r / 4)).tolist()},
        "zy": {"kind": "api", "thresholds": r.tolist(), "weights": (0.01 * np.exp(-r / 3)).tolist(),
               "poly": [0.002, -0.0003, 1e-5]},
        "zz": {"kind": cells, "edges": (edges * 0.9).tolist(), "weights": (w[::-1] * 1.3).tolist()},
    }
    if creep:
        for k in ("yy", "zy", "zz"):
            s[k]["creep"] = creep
    return s


@pytest.mark.parametrize("cells", ["preisach", "everett"])
@pytest.mark.parametrize("with_creep", [False, True])
def test_compiled_front_end_matches_the_numpy_reference(with_creep, cells):
    spec = _spec(with_creep, cells)
    U = _voltages(7 if with_creep else 8)
    if cells == "everett" and with_creep:
        U = U[:25_000]  # (the numpy everett reference with creep takes ~20 s over 1e5; 1e5 without creep)
    n = U.shape[0]
    ref = FrontEnd(spec, TS)
    g_ref = np.vstack([ref.run(U[: n // 2]), ref.run(U[n // 2:])])  # state carries over between calls
    g_c = core_front_end(spec, TS).run(U)
    assert g_ref.shape == g_c.shape == (n, 4)
    assert np.all(np.isfinite(g_c))
    ranges = np.ptp(g_ref, axis=0)
    assert np.all(ranges > 0.5)  # every transfer moves: the comparison is not of zeros
    np.testing.assert_allclose(g_c, g_ref, rtol=0, atol=1e-10)


def test_a_wrong_linear_term_is_seen():
    """The comparison can fail: a front end without the Preisach linear term differs by a_1 u."""
    spec = _spec(False)
    U = _voltages(9)
    g_ref = FrontEnd(spec, TS).run(U)
    spec["yy"]["linear"] = 0.0
    g_c = core_front_end(spec, TS).run(U)
    assert np.max(np.abs(g_c[:, 0] - g_ref[:, 0])) > 1.0


def test_everett_full_memory_steps_and_unipolar_grid_match_the_numpy_reference():
    """everett where its memory rules matter: 400 nested reversals (the memory of M = N + 34 points
    overflows and forgets inner loops), steps past older turning points, a grid with every edge >= 0."""
    rng = np.random.default_rng(11)
    k = np.arange(4000)
    amp = 8.5 * (1 - k / 4400)
    uy = amp * np.where(k % 10 < 5, 1.0, -1.0) * (1 + 0.05 * rng.standard_normal(k.size))  # nested, steps
    uz = np.clip(np.cumsum(rng.normal(0, 0.2, k.size)), -3, 13)
    uz[::50] = rng.uniform(-3, 13, k.size // 50)
    U = np.column_stack([uy, uz])
    U[rng.integers(0, k.size, 20), 0] = np.nan
    spec = _spec(False, "everett")
    spec["yz"] = {"kind": "everett", "edges": [0.0, 0.5, 1.5, 3, 4, 6, 7.5, 9, 10.0],  # unipolar
                  "weights": np.random.default_rng(2).uniform(0.0, 0.3, 36).tolist(), "linear": 0.2}
    g_ref = FrontEnd(spec, TS).run(U)
    g_c = core_front_end(spec, TS).run(U)
    assert np.all(np.ptp(g_ref, axis=0) > [5, 5, 0.1, 2])  # every transfer moves (zy: a small api)
    np.testing.assert_allclose(g_c, g_ref, rtol=0, atol=1e-10)


def test_a_wrong_everett_memory_is_seen():
    """The comparison can fail: the same everett weights run as preisach (relays at cell centres) differ
    by more than 1e-10 (the staircase against the continuous output)."""
    spec = _spec(False, "everett")
    U = _voltages(9)[:5000]
    g_ref = FrontEnd(spec, TS).run(U)
    spec["zz"]["kind"] = "preisach"
    g_c = core_front_end(spec, TS).run(U)
    assert np.max(np.abs(g_c[:, 3] - g_ref[:, 3])) > 1e-3
