"""The compiled front end (piezo_uio._core.Hysteresis, the C++ operators of the runtime observer, the C
API and the firmware) against the numpy reference (piezo_uio.hysteresis), both written from
docs/hysteresis.md independently: every kind, with and without creep, the Preisach linear term,
non-finite voltages, 1e5 samples.

Tolerance 1e-10 um (the issue's bound): the two differ only in summation order (prefix sums of the
Preisach rows, the creep recursion written as z += b (h - z)), ~1e-14 of outputs of ~20 um."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_uio.frontend import core_front_end
from piezo_uio.hysteresis import FrontEnd

TS = 5e-5
N = 100_000


def _voltages(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(N) * TS
    walk = np.cumsum(rng.normal(0, 0.05, (N, 2)), axis=0)
    U = 7 * np.sin(2 * np.pi * np.array([0.7, 1.3]) * t[:, None]) * np.exp(-t[:, None] / 3) + walk
    U[N // 3: N // 3 + 2000] = [6.0, -4.0]  # held steps (creep)
    U[rng.integers(0, N, 30), rng.integers(0, 2, 30)] = np.nan
    U[rng.integers(0, N, 5), 0] = np.inf
    return U


def _spec(with_creep: bool) -> dict:
    rng = np.random.default_rng(3)
    n = 18
    edges = np.linspace(-9.0, 9.5, n + 1)  # no centre at 0
    w = rng.uniform(0.0, 0.08, n * (n + 1) // 2)
    r = np.linspace(0, 8, 12)
    creep = {"time_constants": [0.01, 0.1, 1.0], "gains": [0.02, -0.01, 0.04]} if with_creep else None
    s = {
        "yy": {"kind": "preisach", "edges": edges.tolist(), "weights": w.tolist(), "linear": 4.1},
        "yz": {"kind": "pi", "thresholds": r.tolist(), "weights": (-0.03 * np.exp(-r / 4)).tolist()},
        "zy": {"kind": "api", "thresholds": r.tolist(), "weights": (0.01 * np.exp(-r / 3)).tolist(),
               "poly": [0.002, -0.0003, 1e-5]},
        "zz": {"kind": "preisach", "edges": (edges * 0.9).tolist(), "weights": (w[::-1] * 1.3).tolist()},
    }
    if creep:
        for k in ("yy", "zy", "zz"):
            s[k]["creep"] = creep
    return s


@pytest.mark.parametrize("with_creep", [False, True])
def test_compiled_front_end_matches_the_numpy_reference(with_creep):
    spec = _spec(with_creep)
    U = _voltages(7 if with_creep else 8)
    ref = FrontEnd(spec, TS)
    g_ref = np.vstack([ref.run(U[: N // 2]), ref.run(U[N // 2:])])  # state carries over between calls
    g_c = core_front_end(spec, TS).run(U)
    assert g_ref.shape == g_c.shape == (N, 4)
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
