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
    if v != 0.0:  # the state matters: outputs apart from the demagnetised start's by > 1e-3 um (measured > 1 um)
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


# --------------------------------------------------------------------------------------------------
# fit_class's solves: the Gram blocks of the extra columns without row copies, the same optimum as the
# plain bounded least squares on the stacked rows


def _fit_case(offset: bool):
    """Columns of a 2 Hz decaying sine (D a lightly damped second order, at rest), y from an everett
    truth with creep through the same D plus a small offset, the held-out split of fit_hysteresis."""
    from piezo_uio.identification import hysteresis_fit as hf
    from piezo_uio.identification.hysteresis_columns import Columns

    ts = 1e-3
    t = np.arange(6000) * ts
    u = 5.0 * np.exp(-t / 2.0) * np.sin(2 * np.pi * 2 * t)
    dyn = ([0.02, 0.0], [1.0, -1.6, 0.62])
    rows = np.arange(0, u.size, 2)
    truth = dataclasses.replace(_params()["everett"], edges=np.linspace(u.min(), u.max(), 9), creep=CREEP)
    y = gamma_rows(truth, ts, u, 0.0, dyn, np.arange(u.size)) + (0.3 if offset else 0.0)
    cols = Columns(u, hf._prefix(0.0, 0.0, 200), dyn, ts, rows)
    fit_rows = hf.heldout_mask(u)[rows] == 0
    return cols, y[rows], fit_rows, (np.ones(rows.size) if offset else None), ts


def _plain_fit(cols, yr, kind, size, creep, sign, fit_rows, offset_col, ts):
    """The solves as they were: every column stacked, bounded_lsq on the rows (no Gram given)."""
    import math

    import scipy.signal

    from piezo_uio.identification.bounded_lsq import bounded_lsq
    from piezo_uio.identification.hysteresis_columns import (
        CREEP_MAX_GAIN,
        CREEP_TAUS,
        PREISACH_RIDGE,
        PREISACH_SMOOTH,
    )

    X = cols.everett(size)[1] if kind == "everett" else np.column_stack([cols.pi(size)[1], cols.poly()])
    nb = X.shape[1] - 1 if kind == "everett" else size
    lb, ub = np.full(X.shape[1], -np.inf), np.full(X.shape[1], np.inf)
    (lb if sign > 0 else ub)[:nb] = 0.0
    penalty = (size, PREISACH_RIDGE, PREISACH_SMOOTH) if kind == "everett" else None

    def solve(Xc, m):
        Xa = Xc if offset_col is None else np.column_stack([Xc, offset_col])
        noff = int(offset_col is not None)
        lba = np.r_[lb, np.zeros(m), np.full(noff, -np.inf)]
        uba = np.r_[ub, np.full(m, CREEP_MAX_GAIN), np.full(noff, np.inf)]
        th = bounded_lsq(Xa[fit_rows], yr[fit_rows], lba, uba, penalty)
        return th, Xa @ th

    th, pred = solve(X, 0)
    if creep:
        for _ in range(3):
            dh = X @ th[:X.shape[1]]
            Z = []
            for tau in CREEP_TAUS:
                am = math.exp(-ts * cols.step / tau)
                Z.append(scipy.signal.lfilter([1 - am], [1, -am], dh, zi=[am * dh[0]])[0])
            th, pred = solve(np.column_stack([X, np.column_stack(Z)]), len(CREEP_TAUS))
    return th, pred


@pytest.mark.parametrize("offset", [False, True], ids=["at-rest", "offset"])
@pytest.mark.parametrize("kind,size,creep", [("everett", 6, False), ("everett", 6, True), ("api", 8, True)])
def test_fit_class_solves_are_the_plain_least_squares(kind, size, creep, offset):
    from piezo_uio.identification.hysteresis_columns import fit_class

    cols, yr, fit_rows, offset_col, ts = _fit_case(offset)
    params, off, pred = fit_class(cols, yr, kind, size, creep, 1, fit_rows, offset_col, ts)
    th, pred_plain = _plain_fit(cols, yr, kind, size, creep, 1, fit_rows, offset_col, ts)
    # the same normal equations summed in another order (X' E from E zeroed off the fitted rows): the
    # optimum to 1e-9 of the displacement range (measured <= 4e-13; a creep gain on its bound included)
    scale = float(np.ptp(yr))
    assert np.max(np.abs(pred - pred_plain)) < 1e-9 * scale
    assert (off != 0.0) == offset
    if offset:
        assert abs(off - th[-1]) < 1e-9 * scale
    if creep:  # creep gains (relative, <= 0.25) to 1e-8 (measured ~1e-12)
        np.testing.assert_allclose(params.creep.gains, th[-3 - int(offset):len(th) - int(offset)], atol=1e-8)


def test_gram_from_a_subset_and_from_a_reference_state():
    from piezo_uio.identification import hysteresis_fit as hf
    from piezo_uio.identification.hysteresis_columns import Columns, _gram

    cols, yr, fit_rows, _, ts = _fit_case(False)
    X = cols.everett(6)[1]
    direct = lambda X, m: (X[m].T @ X[m], X[m].T @ yr[m])  # noqa: E731
    key = ("everett", 6, "gram")
    G1, b1 = _gram(cols, key, X, yr, fit_rows)
    assert _gram(cols, key, X, yr, fit_rows)[0] is G1  # kept per set of rows
    every = np.ones_like(fit_rows)
    G2, b2 = _gram(cols, key, X, yr, every)  # from the subset: only the held-out rows added
    # (the same sums in another order: 1e-12 relative, measured ~1e-15)
    for got, want in zip((G2, b2), direct(X, every)):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))
    # another initial state (an excursion to -4 V): only the head rows differ
    other = Columns(cols.log, hf._prefix(0.0, -4.0, 200), cols.dyn, ts, cols.rows, reference=cols)
    Xo = other.everett(6)[1]
    differ = np.any(Xo != X, axis=1)
    assert differ.any() and not differ.all()
    G3, b3 = _gram(other, key, Xo, yr, fit_rows, reference=cols)
    for got, want in zip((G3, b3), direct(Xo, fit_rows)):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))


def test_bounded_lsq_rows_as_a_callable():
    from piezo_uio.identification.bounded_lsq import bounded_lsq

    rng = np.random.default_rng(0)
    X = rng.standard_normal((200, 5))
    y = X @ np.array([1.0, 0.5, -0.2, 0.0, 2.0]) + 0.01 * rng.standard_normal(200)
    lb, ub = np.array([0, 0, -np.inf, 0, -np.inf]), np.full(5, np.inf)
    want = bounded_lsq(X, y, lb, ub)
    got = bounded_lsq(lambda: X, y, lb, ub, gram=(X.T @ X, X.T @ y), n_rows=200)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)  # the same Gram: the same solve (weights ~1)
    with pytest.raises(ValueError, match="n_rows"):
        bounded_lsq(lambda: X, y, lb, ub)
