"""piezo_uio.hysteresis: the reference operators of docs/hysteresis.md (pi, api, preisach, creep)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from piezo_uio.errors import ModelError
from piezo_uio.hysteresis.front_end import build_operator, sequential_reference
from piezo_uio.hysteresis.play import play_outputs, play_outputs_scan
from piezo_uio.hysteresis.preisach import preisach_centres, preisach_initial, relay_outputs
from piezo_uio.model.hysteresis_params import (
    APIParams,
    CreepParams,
    PIParams,
    PreisachParams,
    hysteresis_to_dict,
    parse_hysteresis,
    scaled,
)

TS = 5e-5
PEER = Path(__file__).resolve().parents[2] / "shared" / "peer_vectors" / "backlash.json"


def _walk(n, seed, scale=0.4, nan_at=()):
    rng = np.random.default_rng(seed)
    u = np.clip(np.cumsum(rng.standard_normal(n)) * scale, -11, 11)
    u[list(nan_at)] = np.nan
    return u


def _all_kinds(seed=0, creep=True):
    rng = np.random.default_rng(seed)
    cr = CreepParams([0.004, 0.03], [0.08, -0.03]) if creep else None
    e = np.linspace(-10, 10, 14)
    return [
        PIParams([0.0, 0.7, 1.5, 3.0], [1.2, 0.4, 0.2, 0.1], cr),
        APIParams([0.0, 0.7, 1.5, 3.0], [-1.2, -0.4, -0.2, -0.1], [0.02, -0.003, 1e-4], cr),
        PreisachParams(e, rng.standard_normal(13 * 14 // 2), cr, linear=0.9),
    ]


@pytest.mark.parametrize("kind", [0, 1, 2])
def test_vectorised_equals_the_per_sample_definition(kind):
    # the definitions looped sample by sample (sequential_reference) against the vectorised forms, in
    # chunks (state carried over) and with non-finite samples (held); sums of ~20 terms of size ~10:
    # 1e-11 allows a few ulps of reordering, a wrong relay or play is >= 1e-3
    p = _all_kinds(kind)[kind]
    u = _walk(5000, 10 + kind, nan_at=(0, 17, 18, 2500))
    want = sequential_reference(p, u, TS)
    op = build_operator(p, TS)
    got = np.concatenate([op.run(u[:1]), op.run(u[1:1234]), op.run(u[1234:])])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-11)
    op.reset()
    np.testing.assert_allclose(op.run(u), want, rtol=0, atol=1e-11)


def test_play_scan_is_bit_exact_and_matches_the_peer_vectors():
    u = _walk(3001, 3, nan_at=(5, 6, 700))
    r = np.array([0.0, 0.25, 1.0, 4.0])
    s = np.zeros(r.size)
    want = np.empty((u.size, r.size))
    for k, x in enumerate(u):
        if np.isfinite(x):
            s = np.maximum(x - r, np.minimum(x + r, s))
        want[k] = s
    np.testing.assert_array_equal(play_outputs(u, r), want)
    # the compiled recursion and the numpy scan: the same bits, from any initial state
    s0 = np.array([0.3, -2.0, 0.5, 1.5])
    np.testing.assert_array_equal(play_outputs(u, r, s0), play_outputs_scan(u, r, s0))
    np.testing.assert_array_equal(play_outputs_scan(u, r), want)
    if not PEER.exists():
        pytest.skip(f"peer vectors not found at {PEER}")
    cases = json.loads(PEER.read_text())["cases"]
    for c in cases:
        got = play_outputs(np.asarray(c["x"], float), [c["deadband"] / 2.0], [c["initial"]])[:, 0]
        np.testing.assert_allclose(got, c["expected"], rtol=0, atol=1e-12, err_msg=c["name"])


def test_preisach_with_a_diagonal_density_is_a_pi():
    # relays (c_i, c_i - m h) on the diagonal m, weight h w_m, are the play of threshold m h / 2 (the
    # classical PI as a Preisach model); exact (up to a constant) for inputs on the cell edges, where
    # ">= alpha" and "<= beta" are symmetric
    N, h = 20, 0.5
    e = (np.arange(N + 1) - N / 2) * h
    wm = np.array([1.0, 0.5, 0.3, 0.2])
    ii, jj = np.tril_indices(N)
    m = ii - jj
    mu = np.where(m < wm.size, h * wm[np.minimum(m, wm.size - 1)], 0.0)
    rng = np.random.default_rng(1)
    idx = np.clip(np.cumsum(rng.integers(-3, 4, 600)) + N // 2, 0, N)
    u = np.r_[e[-1], e[idx]]  # a first excursion to the top wipes both memories out
    g_pre = build_operator(PreisachParams(e, mu)).run(u)
    g_pi = build_operator(PIParams(np.arange(wm.size) * h / 2, wm)).run(u)
    d = g_pre - g_pi
    np.testing.assert_allclose(d - d[0], 0.0, atol=1e-12)
    # and it is not a PI for a non-diagonal density (the test above can fail)
    mu2 = mu.copy()
    mu2[(ii == 15) & (jj == 3)] = 0.7
    d2 = build_operator(PreisachParams(e, mu2)).run(u) - g_pi
    assert np.ptp(d2) > 0.5


@pytest.mark.parametrize("kind", [0, 1, 2])
def test_return_point_memory_and_wiping_out(kind):
    p = _all_kinds(kind, creep=False)[kind]
    op = build_operator(p)
    # up to 6 V, down to -4, up to 3: then a minor loop 3 -> -1 -> 3 returns to the same point
    path = np.r_[np.linspace(0, 6, 61), np.linspace(6, -4, 101), np.linspace(-4, 3, 71)]
    minor = np.r_[np.linspace(3, -1, 41), np.linspace(-1, 3, 41)]
    g = op.run(np.r_[path, minor])
    assert abs(g[len(path) + len(minor) - 1] - g[len(path) - 1]) < 1e-12  # return-point memory
    assert np.ptp(g[len(path):]) > 0.05  # the minor loop did move the output
    # wiping-out: beyond the previous maximum (8 > 6) the memory of everything before is gone
    op.reset()
    a = op.run(np.r_[path, minor, np.linspace(3, 8, 51), np.linspace(8, 1, 71)])
    op.reset()
    b = op.run(np.r_[np.linspace(0, 8, 81), np.linspace(8, 1, 71)])
    assert abs(a[-1] - b[-1]) < 1e-12


@pytest.mark.parametrize("kind", [0, 1, 2])
def test_rate_independence(kind):
    # the same turning points sampled 1x and 7x as finely: equal outputs at the shared samples
    p = _all_kinds(kind, creep=False)[kind]
    turns = np.array([0.0, 5.0, -3.0, 2.0, -7.5, 9.0, 1.0])
    coarse = np.concatenate([np.linspace(a, b, 21)[:-1] for a, b in zip(turns[:-1], turns[1:])])
    fine = np.concatenate([np.linspace(a, b, 141)[:-1] for a, b in zip(turns[:-1], turns[1:])])
    gc = build_operator(p).run(coarse)
    gf = build_operator(p).run(fine)
    np.testing.assert_allclose(gf[::7], gc, rtol=0, atol=1e-11)


def test_creep_step_response_is_analytic():
    # h = H constant from k = 0 (a PI with one r = 0 hysteron: h = w u):
    # g[k] = H (1 + sum c_m (1 - a_m^(k+1))), a_m = exp(-Ts / tau_m)
    tau = np.array([0.002, 0.02, 0.2])
    c = np.array([0.05, 0.03, -0.01])
    p = PIParams([0.0], [2.0], CreepParams(tau, c))
    k = np.arange(20000)
    g = build_operator(p, TS).run(np.full(k.size, 3.0))
    a = np.exp(-TS / tau)
    want = 6.0 * (1 + np.sum(c[None, :] * (1 - a[None, :] ** (k[:, None] + 1)), axis=1))
    np.testing.assert_allclose(g, want, rtol=1e-12)
    # static gain (1 + sum c) times that of h
    assert abs(g[-1] / 6.0 - (1 + c[:2].sum() + c[2] * (1 - a[2] ** 20000))) < 1e-12
    # a non-finite input holds h, the creep keeps running on the held value
    u = np.r_[np.full(10, 3.0), np.full(10, np.nan)]
    g2 = build_operator(p, TS).run(u)
    np.testing.assert_allclose(g2, want[:20], rtol=1e-12)


def test_preisach_rows_and_relays_agree_and_start_demagnetised():
    e = np.linspace(-9, 9, 10)
    c = preisach_centres(e)
    R0 = preisach_initial(e)
    ii, jj = np.tril_indices(c.size)
    np.testing.assert_array_equal(R0, (c[ii] + c[jj] < 0).astype(float))
    u = _walk(800, 5)
    R = relay_outputs(u, e)
    w = np.random.default_rng(2).standard_normal(R.shape[1])
    g = build_operator(PreisachParams(e, w)).run(u)
    np.testing.assert_allclose((R - R0) @ w, g, atol=1e-12)
    # at rest (u = 0 and every relay with c_i + c_j < 0 up): g = 0 like a PI, when no cell centre is
    # exactly 0 (docs/hysteresis.md: a centre at 0 has its relay (0, 0) switched up by u = 0)
    e_even = np.linspace(-9, 9, 11)
    w_even = np.random.default_rng(3).standard_normal(55)
    assert build_operator(PreisachParams(e_even, w_even)).run(np.zeros(3)).tolist() == [0.0, 0.0, 0.0]
    assert c[4] == 0.0
    i00 = int(np.flatnonzero((ii == 4) & (jj == 4))[0])
    np.testing.assert_allclose(build_operator(PreisachParams(e, w)).run(np.zeros(2)), w[i00], rtol=1e-15)
    # saturation outside [c_0, c_N-1]
    g = build_operator(PreisachParams(e, w)).run(np.array([20.0, 30.0, -20.0, -40.0]))
    assert g[0] == g[1] and g[2] == g[3]


def test_dict_round_trip_and_scaling():
    for p in _all_kinds(4):
        d = hysteresis_to_dict(p)
        q = parse_hysteresis(d, "m.json", "hysteresis.yy")
        assert q == p and build_operator(d, TS).to_dict() == d
        s = scaled(p, -2.5)
        u = _walk(300, 7)
        h1 = build_operator(p, TS).run(u)
        h2 = build_operator(s, TS).run(u)
        np.testing.assert_allclose(h2, -2.5 * h1, rtol=1e-13, atol=1e-13)
    # version 1: a classical PI without "kind"
    v1 = {"thresholds": [0, 1], "weights": [1, 0.5]}
    assert parse_hysteresis(v1, version=1) == PIParams([0, 1], [1, 0.5])
    with pytest.raises(ModelError, match="needs a version 2"):
        hysteresis_to_dict(_all_kinds(0)[2], version=1)


@pytest.mark.parametrize("d, msg", [
    ({"kind": "bouc"}, r"hysteresis.yz.kind: unknown kind 'bouc'"),
    ({"thresholds": [0], "weights": [1], "poly": [1]}, r"hysteresis.yz.poly: unexpected key for kind 'pi'"),
    ({"kind": "pi", "thresholds": [0, 0], "weights": [1, 1]}, r"thresholds\[1\]: .*strictly increasing"),
    ({"kind": "pi", "thresholds": [0, 1], "weights": [1, -1]}, r"weights\[1\]: .*mixed signs"),
    ({"kind": "api", "thresholds": [0], "weights": [1], "poly": [1, 2, 3, 4]}, r"poly: at most 3"),
    ({"kind": "preisach", "edges": [0, 1, 2], "weights": [1, 2]}, r"weights: 2 cells need .* 3 weights"),
    ({"kind": "preisach", "edges": [0, 2, 1], "weights": [1, 2, 3]}, r"edges\[2\]: edges must be strictly"),
    ({"kind": "pi", "thresholds": [0], "weights": [1], "creep": {"time_constants": [0.0], "gains": [1]}},
     r"creep.time_constants\[0\]: must be > 0"),
    ({"kind": "pi", "thresholds": [0], "weights": [1], "creep": {"time_constants": [1, 2], "gains": [1]}},
     r"creep: time_constants \(2\) and gains \(1\) differ"),
    ({"kind": "pi", "thresholds": [0], "weights": [1], "edges": [1]}, r"hysteresis.yz.edges: unexpected key"),
    ({"kind": "pi", "thresholds": [0], "weights": [1], "linear": 1}, r"hysteresis.yz.linear: unexpected key"),
    ({"kind": "preisach", "edges": [0, 1], "weights": [1], "linear": "a"}, r"hysteresis.yz.linear: expected a number"),
    ({"kind": "pi", "thresholds": [0], "weights": ["x"]}, r"weights\[0\]: expected a number"),
])
def test_bad_parameters_name_the_key(d, msg):
    with pytest.raises(ModelError, match=r"^m\.json: .*" + msg):
        parse_hysteresis(d, "m.json", "hysteresis.yz")
