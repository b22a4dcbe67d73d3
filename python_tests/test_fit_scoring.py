"""The hysteresis fit's scoring and solves: the compiled operator of one transfer
(``_core.HysteresisTransfer``, behind ``initial_state.gamma_from`` / ``gamma_rows``) against the numpy
operators of :mod:`piezo_uio.hysteresis` (the reference) for every class with and without creep, from
the state of an earlier excursion; and the fit's solves against the plain least squares they replace."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from piezo_uio import _core
from piezo_uio.hysteresis.initial_state import at_rest_filter, core_operator, gamma_from, gamma_rows, start_operator
from piezo_uio.model.hysteresis_params import APIParams, CreepParams, EverettParams, PIParams, PreisachParams

TS = 5e-5
#: [um] the compiled operator against the numpy one over 60 k samples of outputs up to ~20 um: both are
#: the same recursions in double, summed in another order (measured: <= 1e-13)
TOL_UM = 1e-9


def _log():
    # a decaying sine around 1 V inside +-4 V: the earlier excursions to -7 / +6 V stay in the memory
    t = np.arange(60_000) * TS
    return 1.0 + 3.0 * np.exp(-t / 1.0) * np.sin(2 * np.pi * 3 * t)


def _params():
    rng = np.random.default_rng(3)
    r = 7.0 * (np.arange(10) / 10) ** 1.55
    pw = rng.uniform(0.1, 1.0, 10)
    N = 8
    e = np.linspace(-7.0, 7.0, N + 1)
    w = rng.uniform(0.0, 1.0, N * (N + 1) // 2)
    return {"pi": PIParams(r, pw, None), "api": APIParams(r, pw, [0.01, -0.002, 3e-4], None),
            "everett": EverettParams(e, w, None, linear=0.3), "preisach": PreisachParams(e, w, None, linear=0.3)}


CREEP = CreepParams([0.01, 0.1, 1.0], [0.05, 0.1, 0.02])


@pytest.mark.parametrize("creep", [False, True], ids=["plain", "creep"])
@pytest.mark.parametrize("kind", ["pi", "api", "everett", "preisach"])
@pytest.mark.parametrize("v", [0.0, -7.0, 6.0])
def test_compiled_operator_is_the_numpy_one(kind, creep, v):
    u = _log()
    p = dataclasses.replace(_params()[kind], creep=CREEP if creep else None)
    ref = start_operator(p, TS, v, float(u[0])).run(u)
    g = gamma_from(p, TS, u, v)
    assert np.max(np.abs(g - ref)) < TOL_UM
    if v != 0.0:  # (the state matters: not the demagnetised start's output)
        assert np.max(np.abs(ref - start_operator(p, TS, 0.0, float(u[0])).run(u))) > 1e-3
    # D at rest on the first sample, at rows: one compiled pass
    b, a = [1e-3, 2e-3], [1.0, -1.9, 0.903]
    rows = np.arange(3, u.size, 7)
    want = at_rest_filter(b, a)(ref)[rows]
    assert np.max(np.abs(gamma_rows(p, TS, u, v, (b, a), rows) - want)) < TOL_UM
    assert np.max(np.abs(gamma_rows(p, TS, u, v, None, rows) - ref[rows])) < TOL_UM


def test_compiled_operator_state_and_errors():
    u = _log()
    p = dataclasses.replace(_params()["everett"], creep=CREEP)
    op = start_operator(p, TS, -7.0, float(u[0]))
    op.run(u[:1000])
    cop = core_operator(p, TS, -7.0, float(u[0]))
    cop.run(u[:1000])
    assert cop.kind == "everett"
    np.testing.assert_allclose(cop.creep_state, op.z, rtol=0, atol=TOL_UM)
    # a non-finite voltage holds the hysteresis, the creep runs on (as the numpy operator)
    x = np.r_[u[1000:1100], np.nan, np.nan, u[1100:1200]]
    np.testing.assert_allclose(cop.run(x), op.run(x), rtol=0, atol=TOL_UM)
    with pytest.raises(ValueError, match="transfer"):
        _core.HysteresisTransfer({"kind": "pi", "thresholds": [0.0, 1.0], "weights": [1.0]}, TS)
    with pytest.raises(ValueError, match="rows"):
        cop.run_rows(u[:10], [1.0], [1.0], np.array([3, 2]))
