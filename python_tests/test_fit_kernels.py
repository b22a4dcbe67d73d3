"""The fit kernels of bindings/fit_kernels.cpp (the hysteresis fit's regressor columns through D, at the
decimated rows, by block jumps) against the numpy path they replace: the cell fractions / play outputs
at every sample, scipy.signal.lfilter, then the rows."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from piezo_uio import _core
from piezo_uio.hysteresis.everett import (
    _cell_fractions,
    _EverettMemory,
    _EverettTables,
    everett_cell_columns,
    everett_trace,
)
from piezo_uio.hysteresis.play import play_columns, play_forget_sample, play_outputs_scan, poly_columns

#: max |kernel - lfilter| over the columns' largest |value|. The kernel (D's balanced realisation) is
#: within ~3e-14 of an extended-precision filter on these D's; lfilter's direct form itself is ~1.2e-11
#: off on the order-5 one (both measured on 1.2e5 samples against a long-double DF2T)
REL_TOL = 1e-10


def lightly_damped(order: int):
    """(b, a) of unit DC gain like the identified D_ij: pole pairs |p| = 0.9989 at 0.16 and 0.4 rad (free
    response to 1e-16 in ~33 k samples), a real pole 0.9 for an odd order, zeros at -0.9."""
    p = []
    for w in (0.16, 0.4)[:order // 2]:
        p += [0.9989 * np.exp(1j * w), 0.9989 * np.exp(-1j * w)]
    if len(p) < order:
        p.append(0.9)
    b, a = scipy.signal.zpk2tf([-0.9] * (order - 1), p, 1.0)
    b, a = np.real(b), np.real(a)
    return b * (a.sum() / b.sum()), a


def quasi_static(n: int, seed: int = 0, noise: float = 0.0):
    """A decaying sine of a few periods after a rest (a recommended profile's shape), optional noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)
    u = 8.0 * np.sin(2 * np.pi * t / (n / 4)) * np.exp(-t / n) + noise * rng.standard_normal(n)
    return np.r_[np.zeros(700), u]


def _rel(got, want):
    return float(np.max(np.abs(got - want)) / max(float(np.max(np.abs(want))), 1e-300))


def _everett_inputs(u, N):
    edges = np.linspace(u.min(), u.max(), N + 1)
    tab = _EverettTables(edges, np.zeros(N * (N + 1) // 2))
    _, A, B, sg = everett_trace(u, tab, _EverettMemory(tab))
    return tab, edges, A, B, sg


@pytest.mark.parametrize("order", [1, 3, 4, 5])
@pytest.mark.parametrize("noise", [0.0, 0.02])
def test_everett_moving_columns_match_lfilter_on_a_long_log(order, noise):
    u = quasi_static(120_000 if noise == 0.0 else 30_000, seed=order, noise=noise)  # (noise: a slow trace)
    tab, edges, A, B, sg = _everett_inputs(u, 9)
    b, a = lightly_damped(order)
    X = _cell_fractions(tab, A, B, sg, transposed=True)
    for rows in (np.arange(13, u.size, 46), np.unique(np.random.default_rng(1).integers(0, u.size, 2500))):
        want = scipy.signal.lfilter(b, a, X, axis=1)[:, rows].T
        got = _core.everett_moving_columns(A, B, sg, edges, b, a, rows)
        assert _rel(got, want) < REL_TOL, (order, noise, _rel(got, want))


@pytest.mark.parametrize("order", [0, 3])
def test_everett_cell_columns_compiled_equal_the_numpy_chunks(order):
    # increasing rows go to the kernel (moving and frozen part in one pass); the same rows reversed take
    # the numpy path (fractions per chunk, lfilter, the frozen part as step responses)
    u = np.r_[quasi_static(40_000, noise=0.01), 3.0 * np.sin(np.arange(20_000) / 900.0)]
    edges = np.linspace(u.min(), u.max(), 8)
    filt = lightly_damped(order) if order else None
    rows = np.arange(11, u.size, 46)
    got = everett_cell_columns(u, edges, filt=filt, rows=rows, linear=True)
    want = everett_cell_columns(u, edges, filt=filt, rows=rows[::-1], chunk=4093, linear=True)[::-1]
    assert got.shape == (rows.size, 7 * 8 // 2 + 1)
    assert _rel(got, want) < (REL_TOL if order else 1e-15)  # (order 0: sums in another order)


def test_everett_moving_columns_order_zero_are_the_fractions():
    u = quasi_static(20_000, noise=0.01)
    tab, edges, A, B, sg = _everett_inputs(u, 6)
    rows = np.arange(0, u.size, 7)
    want = 0.5 * _cell_fractions(tab, A[rows], B[rows], sg[rows])
    got = _core.everett_moving_columns(A, B, sg, edges, [0.5], [1.0], rows)
    np.testing.assert_array_equal(got, want)  # (no filter state: the same products)


@pytest.mark.parametrize("poles, zeros", [([0.99] * 3, []), ([0.9989 * np.exp(0.16j), 0.9989 * np.exp(-0.16j), 0.5], [0.5])],
                         ids=["triple pole", "pole cancelled"])
def test_filters_without_a_modal_form_or_a_balanced_one(poles, zeros):
    # a triple pole (no eigenvector basis: balanced all the same); a pole cancelled by a zero (a singular
    # Gramian: the kernel keeps the direct form and jumps only as far as its A^g stays small)
    b, a = scipy.signal.zpk2tf(zeros, poles, 1.0)
    b, a = np.real(b), np.real(a)
    b = b * (a.sum() / b.sum())
    u = quasi_static(60_000, noise=0.01)
    tab, edges, A, B, sg = _everett_inputs(u, 5)
    rows = np.arange(5, u.size, 46)
    want = scipy.signal.lfilter(b, a, _cell_fractions(tab, A, B, sg, transposed=True), axis=1)[:, rows].T
    assert _rel(_core.everett_moving_columns(A, B, sg, edges, b, a, rows), want) < REL_TOL
    S = play_outputs_scan(u, [0.0, 0.3, 1.0])
    want = scipy.signal.lfilter(b, a, S, axis=0)[rows]
    assert _rel(play_columns(u, [0.0, 0.3, 1.0], (b, a), rows), want) < REL_TOL


@pytest.mark.parametrize("order", [1, 3, 5])
def test_pi_columns_match_lfilter_of_the_plays(order):
    u = quasi_static(150_000, seed=order, noise=0.01)
    u[5000:5040] = np.nan  # held plays
    r = np.array([0.0, 0.2, 0.7, 1.5, 3.0, 6.0])
    s0 = np.array([0.0, 0.1, -0.5, 1.0, 2.0, -4.0])
    b, a = lightly_damped(order)
    S = play_outputs_scan(u, r, s0)
    for rows in (np.arange(0, u.size, 46), np.unique(np.random.default_rng(2).integers(0, u.size, 3000))):
        want = scipy.signal.lfilter(b, a, S, axis=0)[rows]
        got = play_columns(u, r, (b, a), rows, initial=s0)
        assert _rel(got, want) < REL_TOL, (order, _rel(got, want))


def test_pi_columns_without_filter_are_the_plays_bit_for_bit():
    u = quasi_static(30_000, noise=0.05)
    r = np.array([0.0, 0.5, 2.0])
    rows = np.arange(3, u.size, 11)
    np.testing.assert_array_equal(play_columns(u, r, None, rows), play_outputs_scan(u, r)[rows])
    np.testing.assert_array_equal(play_columns(u[:50], r), play_outputs_scan(u[:50], r))


@pytest.mark.parametrize("order", [0, 3, 5])
def test_poly_columns_match_lfilter_of_the_powers(order):
    u = quasi_static(100_000, seed=order, noise=0.01)
    filt = lightly_damped(order) if order else None
    rows = np.arange(7, u.size, 46)
    want = np.column_stack([(scipy.signal.lfilter(*filt, u ** p) if filt else u ** p)[rows] for p in (2, 3, 4)])
    assert _rel(poly_columns(u, (2, 3, 4), filt, rows), want) < (REL_TOL if order else 1e-15)  # (products vs pow: 1 ulp)


def test_play_sum_is_the_weighted_play_outputs():
    u = quasi_static(50_000, noise=0.02)
    u[100:130] = np.nan
    r = np.array([0.0, 0.4, 1.1, 3.0])
    w = np.array([0.9, -0.2, 0.5, 0.05])
    s0 = np.array([0.0, 0.3, -1.0, 2.5])
    g, state = _core.play_sum(u, r, w, s0)
    S = play_outputs_scan(u, r, s0)
    np.testing.assert_array_equal(state, S[-1])  # (the same clips)
    assert _rel(g, S @ w) < 1e-15  # (sums in another order: rounding)


def _forget_numpy(u, r):
    big = np.full(len(r), 1e300)
    apart = np.flatnonzero(np.any(play_outputs_scan(u, r, -big) != play_outputs_scan(u, r, big), axis=1))
    return int(apart[-1] + 1) if apart.size else 0


@pytest.mark.parametrize("case", ["sine", "nan head", "never", "no plays", "empty"])
def test_play_forget_sample_is_where_the_extreme_starts_agree(case):
    u = quasi_static(20_000, noise=0.01)
    r = np.array([0.0, 0.5, 2.0, 5.0])
    if case == "nan head":
        u[:900] = np.nan
    elif case == "never":
        r = np.array([0.0, 50.0])  # wider than the log's range: the plays from +-1e300 never meet
    elif case == "no plays":
        r = np.zeros(0)
    elif case == "empty":
        u = u[:0]
    assert play_forget_sample(u, r) == _forget_numpy(u, r)


def test_kernels_refuse_rows_that_are_not_increasing_sample_indices():
    u = np.linspace(0, 1, 100)
    for rows in ([3, 3], [5, 2], [-1], [100]):
        with pytest.raises(ValueError, match="rows"):
            _core.pi_columns(u, [0.0], [0.0], [1.0], [1.0], np.array(rows))
        with pytest.raises(ValueError, match="rows"):
            _core.everett_moving_columns(u, u, np.ones(100), [0.0, 1.0], [1.0], [1.0], np.array(rows))
    with pytest.raises(ValueError, match="filter"):
        _core.pi_columns(u, [0.0], [0.0], [1.0], [0.0], np.array([1]))
