"""The "everett" kind (continuous Preisach, docs/hysteresis.md): the numpy reference against the
definition, the regressor columns of its fit, and identify choosing it where the hysteresis is a
continuous-density Preisach operator."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_uio.hysteresis.everett import everett_cell_columns
from piezo_uio.hysteresis.front_end import build_operator, sequential_reference
from piezo_uio.identification.hysteresis_fit import fit_hysteresis
from piezo_uio.model.conventions import EVERETT_EXTRA_MEMORY
from piezo_uio.model.hysteresis_params import (
    EverettParams,
    PreisachParams,
    hysteresis_to_dict,
    parse_hysteresis,
    scaled,
)

TS = 1e-3


def _params(N=6, seed=0, lo=-7.0, hi=7.3, linear=0.3):
    rng = np.random.default_rng(seed)
    return EverettParams(np.linspace(lo, hi, N + 1), rng.uniform(0.0, 1.0, N * (N + 1) // 2), linear=linear)


def _area_reference(p, u, sub=400):
    """An independent definition: the relay plane sampled on a sub x sub grid of cell-centred relays
    (each carrying its cell's mass / its share of the cell), every relay switched by the rule
    'up after u >= alpha, down after u <= beta', from the demagnetised staircase of the spec."""
    e = p.edges
    N = e.size - 1
    x = np.linspace(e[0], e[-1], sub + 1)
    xc = 0.5 * (x[:-1] + x[1:])
    A, B = np.meshgrid(xc, xc, indexing="ij")
    inside = B <= A
    ci = np.clip(np.searchsorted(e, A, side="right") - 1, 0, N - 1)
    cj = np.clip(np.searchsorted(e, B, side="right") - 1, 0, N - 1)
    M = np.zeros((N, N))
    ii, jj = np.tril_indices(N)
    M[ii, jj] = p.weights
    # each relay's mass: its cell's mass / the number of relays of the cell
    count = np.zeros((N, N))
    np.add.at(count, (ci[inside], cj[inside]), 1.0)
    mass = np.where(inside, M[ci, cj] / np.maximum(count[ci, cj], 1), 0.0)
    R = np.zeros_like(mass, dtype=bool)
    seq = []
    k = 0
    while e[N - k] > 0:
        seq.append(e[N - k])
        if not e[k + 1] < 0:
            break
        seq.append(e[k + 1])
        k += 1
    seq.append(0.0)

    def apply(v):
        v = min(max(v, e[0]), e[-1])
        R[A <= v] = True
        R[(B >= v) & (A > v)] = False

    for v in seq:
        apply(v)
    F0 = float(np.sum(mass[R & inside]))
    out = []
    last = 0.0
    for v in u:
        if np.isfinite(v):
            apply(v)
            last = v
        out.append(float(np.sum(mass[R & inside])) - F0 + p.linear * last)
    return np.array(out)


def _walk(n, seed, scale=0.5):
    rng = np.random.default_rng(seed)
    return np.clip(np.cumsum(rng.standard_normal(n)) * scale, -9, 9)


def test_reference_equals_the_relay_plane():
    # a 400 x 400 plane of relays is the continuous model up to the sampling of each cell: the error
    # is the mass of the relays the grid puts on the wrong side of the boundary, ~ mass x h / cell
    # (1 / 400 of a cell per turning point); 2e-2 of a unit cell mass bounds it, while a wrong memory
    # rule (no wiping after a jump, a wrong initial state) is off by a whole cell (>= 0.1)
    p = _params(N=5, seed=2)
    u = np.r_[np.linspace(0, 5, 30), -6.0, 4.0, np.linspace(4, -2, 20), 7.3, -7.0, 2.0, _walk(120, 1)]
    got = build_operator(p).run(u)
    want = _area_reference(p, u)
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-2)


def test_vectorised_equals_the_per_sample_definition_with_nan_and_overflow():
    # noise on a decaying sine, then a decaying alternation of 40 strictly nested turning points: the
    # memory (N + 34 points) overflows
    p = _params(N=6, seed=1)
    t = np.linspace(0, 1, 4000)
    rng = np.random.default_rng(3)
    u = 7.5 * np.sin(2 * np.pi * 5 * t) * (1 - t) + 0.3 * rng.standard_normal(t.size)
    amp = 6.5 - 0.1 * np.arange(40)
    u = np.r_[u, 7.3, np.ravel(np.column_stack([-amp, amp])), _walk(500, 4)]
    u[[0, 100, 101]] = np.nan
    u[300] = np.inf
    op = build_operator(p)
    got = np.concatenate([op.run(u[:777]), op.run(u[777:])])
    np.testing.assert_allclose(got, sequential_reference(p, u), rtol=0, atol=1e-12)
    # the overflow did happen (the memory at its capacity at some point)
    op.reset()
    depth = 0
    for x in u:
        op.run(np.array([x]))
        depth = max(depth, len(op.memory.m))
    assert depth == p.cells + EVERETT_EXTRA_MEMORY


def test_continuous_return_point_memory_and_rest():
    p = _params(N=8, seed=4)
    op = build_operator(p)
    assert np.all(op.run(np.zeros(5)) == 0.0)
    # continuity: a sampled slow input moves the output by at most its slope x the input step
    op.reset()
    u = 7 * np.sin(np.linspace(0, 6 * np.pi, 100001)) * np.linspace(1, 0.2, 100001)
    g = op.run(u)
    slope = np.sum(p.weights) / (p.edges[1] - p.edges[0]) + abs(p.linear)
    assert np.max(np.abs(np.diff(g))) <= slope * np.max(np.abs(np.diff(u))) * 1.0001
    # return-point memory
    op.reset()
    a = op.run(np.r_[np.linspace(0, 5, 50), np.linspace(5, -3, 80), np.linspace(-3, 2, 50), np.linspace(2, -3, 50)])
    assert abs(a[129] - a[-1]) < 1e-12 and abs(a[179] - a[129]) > 0.05
    # the discrete preisach of the same weights is a staircase, everett is not: between two cell
    # centres the discrete output is flat on a rising branch
    c = 0.5 * (p.edges[:-1] + p.edges[1:])
    ramp = np.linspace(c[3] + 1e-3, c[4] - 1e-3, 50)
    gd = build_operator(PreisachParams(p.edges, p.weights, linear=0.0)).run(np.r_[-7.0, ramp])
    ge = build_operator(EverettParams(p.edges, p.weights, linear=0.0)).run(np.r_[-7.0, ramp])
    assert np.ptp(gd[1:]) == 0.0 and np.ptp(ge[1:]) > 0.01


def test_unipolar_grid_starts_at_negative_saturation():
    p = _params(N=4, lo=0.0, hi=100.0, linear=0.0)
    op = build_operator(p)
    g = op.run(np.array([0.0, 50.0, 100.0, 0.0]))
    # from negative saturation, up to 100: every cell up (the total mass), back to 0: all down
    np.testing.assert_allclose(g, [0.0, g[1], np.sum(p.weights), 0.0], atol=1e-12)
    assert 0 < g[1] < np.sum(p.weights)


@pytest.mark.parametrize("n, every", [(6000, 5), (12000, 1)])
def test_columns_reproduce_the_operator_through_a_filter(n, every):
    # (6000, 5): the frozen part through step responses at the rows; (12000, 1): too many rows x
    # changes for that, the frozen part filtered with the moving one
    import scipy.signal

    p = _params(N=7, seed=5)
    u = np.r_[np.zeros(20), _walk(n, 7, 0.3)]
    b, a = scipy.signal.butter(2, 0.1)
    rows = np.arange(3, u.size, every)
    phi = everett_cell_columns(u, p.edges, filt=(b, a), rows=rows, chunk=997)
    g = build_operator(p).run(u) - p.linear * u
    want = scipy.signal.lfilter(b, a, g)[rows]
    np.testing.assert_allclose(phi @ p.weights, want, rtol=0, atol=1e-11)


def test_model_file_round_trip_and_scaling():
    p = _params(N=3)
    d = hysteresis_to_dict(p)
    assert d["kind"] == "everett" and d["linear"] == p.linear
    q = parse_hysteresis(d)
    assert type(q) is EverettParams and q == p
    assert q != PreisachParams(p.edges, p.weights, linear=p.linear)
    s = scaled(q, 2.0)
    assert type(s) is EverettParams and np.allclose(s.weights, 2 * p.weights) and s.linear == 2 * p.linear


def test_identify_chooses_everett_for_a_continuous_preisach_truth():
    from piezo_uio.identification.excitation import quasistatic_profile

    u = quasistatic_profile(TS, amplitude=6.0, frequency=0.5, periods=5, hold=0.6)
    N = 10
    edges = np.linspace(u.min(), u.max(), N + 1)
    ii, jj = np.tril_indices(N)
    c = 0.5 * (edges[:-1] + edges[1:])
    mu = 0.5 * np.exp(-(c[ii] - c[jj]) / 3.0) * (1 + 0.5 * np.tanh(c[ii] + c[jj]))
    truth = EverettParams(edges, mu, linear=3.0)
    y = build_operator(truth).run(u) + 1.5
    fit = fit_hysteresis(u, y, TS, dynamics=([1.0], [1 / 5000.0, 1.0]), compliance=0.8,
                         classes=("pi", "api", "preisach", "everett"),
                         sizes={"pi": (15,), "api": (15,), "preisach": (10,), "everett": (10,)}, fit_offset=True)
    rows = {r["class"]: r for r in fit.table}
    assert fit.name == "everett" and fit.size == 10
    # the truth is in the class (same grid) but the fit's D lags it by ~0.2 ms: measured 0.082 mN held
    # out with the offset and the initial state fitted (0.04 when the rest level was taken as the
    # offset); api 0.31, the discrete relays of the same grid 0.49 (their staircase), a classical PI 1.6
    assert rows["everett"]["heldout_rms_mN"] < 0.12
    assert rows["api"]["heldout_rms_mN"] > 3 * rows["everett"]["heldout_rms_mN"]
    assert rows["preisach"]["heldout_rms_mN"] > 5 * rows["everett"]["heldout_rms_mN"]
    assert rows["pi"]["heldout_rms_mN"] > 15 * rows["everett"]["heldout_rms_mN"]  # (measured 19x)


@pytest.mark.parametrize("seed", range(6))
def test_run_wise_trace_equals_the_per_sample_loop(seed):
    # everett_trace works a monotone run at a time (binary search for the wiping-out points); the
    # per-sample loop of the rules is its reference: equal bit for bit, memory and events included
    from piezo_uio.hysteresis.everett import _everett_trace_loop, _EverettMemory, _EverettTables, everett_trace

    rng = np.random.default_rng(seed)
    N = int(rng.integers(2, 9))
    lo = [-7.0, 0.0, -3.0][seed % 3]
    hi = lo + rng.uniform(5, 15)
    e = np.sort(np.r_[lo, hi, rng.uniform(lo, hi, N - 1)])
    tab = _EverettTables(e, rng.uniform(0, 1, N * (N + 1) // 2))
    amp = np.linspace(hi, 0, 60)
    u = np.r_[np.cumsum(rng.standard_normal(1500)) * 0.7, np.round(rng.uniform(lo - 2, hi + 2, 500), 1),
              np.ravel(np.column_stack([amp, -amp])), np.full(10, hi + 1)]
    u[rng.integers(0, u.size, 5)] = np.nan
    u[rng.integers(0, u.size, 2)] = -np.inf
    m1, m2 = _EverettMemory(tab), _EverettMemory(tab)
    r1 = _everett_trace_loop(u, tab, m1, events=True)
    r2 = everett_trace(u, tab, m2, events=True)
    for a, b in zip(r1[:4] + r1[4] + (r1[5],), r2[:4] + r2[4] + (r2[5],)):
        np.testing.assert_array_equal(a, b)
    assert m1.m == m2.m and m1.C == m2.C


def test_empty_input():
    p = _params(N=4)
    assert build_operator(p).run(np.zeros(0)).shape == (0,)
    assert everett_cell_columns(np.zeros(0), p.edges).shape == (0, 10)
