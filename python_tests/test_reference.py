"""Tests of the independent numpy/scipy reference (piezo_uio.reference.plant) and of the paper model.

Tolerances are stated where they are used, with their reason. "Exact" means bit-for-bit equality:
the play operator only selects between u - r, u + r and the previous state, so every property that
holds mathematically holds exactly in floating point as long as the same u - r, u + r are formed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from piezo_uio.errors import ModelError, PiezoUIOError
from piezo_uio.model.conventions import input_index
from piezo_uio.model.loader import load_model
from piezo_uio.model.model import TRANSFERS
from piezo_uio.model.paper import EQ5_AS_PRINTED, paper_model
from piezo_uio.reference.plant import (
    ReferencePI,
    ReferencePlant,
    discretise,
    exact_zoh_response,
    first_order_step,
    loop_metrics,
    major_loop,
    play,
    second_order_step,
    step_response,
    zoh_response_from_step,
)

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
PEER = SHARED / "peer_vectors" / "backlash.json"


@pytest.fixture(scope="module")
def paper():
    return paper_model()


# ----------------------------------------------------------------------------------------------
# peer vectors (exact)
# ----------------------------------------------------------------------------------------------


def _peer_cases():
    if not PEER.is_file():
        return [pytest.param(None, marks=pytest.mark.skip(reason=f"peer vectors not found ({PEER.name} "
                                                          "in ../shared/peer_vectors)"))]
    cases = json.loads(PEER.read_text())["cases"]
    return [pytest.param(c, id=c["name"]) for c in cases]


def _dyadic(values) -> bool:
    """True when every value is a small multiple of 2^-20, i.e. a double an exact computation can give
    (a decimal such as 0.9 is not: it is how the source printed 1.1 - 0.2)."""
    return all(abs(float(v)) < 2.0**30 and (float(v) * 2.0**20).is_integer() for v in values)


def _check_peer(out, case):
    expected = np.array(case["expected"], dtype=float)
    if _dyadic(case["expected"]):
        # exact: the recursion only selects among x - r, x + r and s, all exact here
        assert out.tolist() == expected.tolist()
    else:
        # the expected values are printed decimals (ufunclab's README shows numpy's repr, e.g. 0.9 for
        # 1.1 - 0.2 = 0.9000000000000001): equal to within 4 ulps of the largest |x|
        tol = 4 * np.finfo(float).eps * max(1.0, np.max(np.abs(case["x"])))
        assert np.max(np.abs(out - expected)) <= tol


@pytest.mark.parametrize("case", _peer_cases())
def test_peer_vectors_play(case):
    _check_peer(play(case["x"], case["deadband"] / 2.0, case["initial"]), case)


@pytest.mark.parametrize("case", _peer_cases())
def test_peer_vectors_single_hysteron_pi(case):
    pi = ReferencePI([case["deadband"] / 2.0], [1.0], state=[case["initial"]])
    _check_peer(pi.run(case["x"]), case)


def test_peer_vectors_mostly_exact():
    # all but the decimal README example are checked bit for bit
    if not PEER.is_file():
        pytest.skip("peer vectors not found")
    cases = json.loads(PEER.read_text())["cases"]
    exact = [c["name"] for c in cases if _dyadic(c["expected"])]
    assert len(exact) >= len(cases) - 1


# ----------------------------------------------------------------------------------------------
# play / PI basics
# ----------------------------------------------------------------------------------------------


def test_play_zero_threshold_is_identity():
    u = np.random.default_rng(1).normal(size=100)
    assert np.array_equal(play(u, 0.0), u)


def test_play_first_sample_updated():
    assert play([3.0], 1.0).tolist() == [2.0]
    assert play([3.0], 1.0, s0=5.0).tolist() == [4.0]


def test_play_rejects_bad_input():
    with pytest.raises(PiezoUIOError, match="threshold"):
        play([0.0], -1.0)
    with pytest.raises(PiezoUIOError, match=r"u\[1\]: non-finite"):
        play([0.0, np.nan], 1.0)


def test_pi_state_kept_between_calls_and_reset():
    rng = np.random.default_rng(2)
    u = rng.uniform(-10, 10, 300)
    pi = ReferencePI([0.0, 1.0, 2.5], [1.0, 0.3, 0.2])
    whole = pi.run(u)
    pi.reset()
    parts = np.concatenate([pi.run(u[:100]), pi.run(u[100:250]), pi.run(u[250:])])
    assert np.array_equal(whole, parts)  # exact: same operations in the same order
    pi.reset()
    assert np.array_equal(pi.run(u), whole)


@pytest.mark.parametrize(
    "r, w, msg",
    [
        ([], [], "empty"),
        ([0.0, 1.0], [1.0], "differ in length"),
        ([0.0, -1.0], [1.0, 1.0], "negative threshold|strictly increasing"),
        ([0.0, 1.0, 1.0], [1.0, 1.0, 1.0], "strictly increasing"),
        ([0.0, np.inf], [1.0, 1.0], "non-finite"),
    ],
)
def test_pi_rejects_bad_parameters(r, w, msg):
    with pytest.raises(ModelError, match=msg):
        ReferencePI(r, w)


# ----------------------------------------------------------------------------------------------
# PI properties
# ----------------------------------------------------------------------------------------------

thresholds_st = st.lists(
    st.floats(0.01, 5.0, allow_nan=False), min_size=1, max_size=8, unique=True
).map(lambda v: [0.0] + sorted(v))


@st.composite
def pi_st(draw, invertible=True, sign=None):
    r = draw(thresholds_st)
    w0 = draw(st.floats(0.2, 3.0))
    rest = draw(st.lists(st.floats(0.0, 1.0), min_size=len(r) - 1, max_size=len(r) - 1))
    w = [w0] + rest
    s = draw(st.sampled_from([1.0, -1.0])) if sign is None else sign
    return np.array(r), s * np.array(w)


inputs_st = st.lists(st.floats(-10.0, 10.0, allow_nan=False), min_size=1, max_size=60)


def _refine(u, n_between, rng):
    """Insert monotone intermediate samples (clipped into each interval) and repeat samples.

    Returns the refined input and the indices of the original samples in it."""
    out, idx = [], []
    prev = 0.0  # the operator starts from rest at u = 0 (zero play states)
    for x in u:
        lo, hi = min(prev, x), max(prev, x)
        inner = np.sort(rng.uniform(lo, hi, n_between))
        if x < prev:
            inner = inner[::-1]
        out.extend(np.clip(inner, lo, hi).tolist())
        out.extend([x] * int(rng.integers(1, 3)))  # the sample itself, sometimes repeated
        idx.append(len(out) - 1)
        prev = x
    return np.array(out), np.array(idx)


@settings(max_examples=60, deadline=None)
@given(pi=pi_st(), u=inputs_st, seed=st.integers(0, 2**31 - 1))
def test_rate_independence(pi, u, seed):
    # Time rescaling (more samples along each monotone piece, repeated samples) changes nothing at the
    # original samples: exact equality (each play output is a selection of the same x -/+ r values).
    r, w = pi
    rng = np.random.default_rng(seed)
    fine, idx = _refine(u, int(rng.integers(0, 5)), rng)
    coarse_out = ReferencePI(r, w).run(u)
    fine_out = ReferencePI(r, w).run(fine)
    assert np.array_equal(fine_out[idx], coarse_out)


@pytest.mark.parametrize("seed", range(5))
def test_rate_independence_sine_fixed_seeds(seed):
    # the same sine at two sample rates, 4k+1 and 20k+1 samples: identical at the common instants
    rng = np.random.default_rng(seed)
    r = np.concatenate([[0.0], np.sort(rng.uniform(0.1, 9.0, 9))])
    w = rng.uniform(0.05, 1.0, 10)
    _, g_coarse = major_loop(r, w, 9.5, samples_per_period=400)
    _, g_fine = major_loop(r, w, 9.5, samples_per_period=2000)
    # exact at the turning points and zero crossings (set exactly); elsewhere the samples differ
    # slightly in sin() rounding, so compare those at 1e-12 (the PI is Lipschitz with constant sum|w|)
    coarse_idx = np.arange(0, 801, 100)
    assert np.array_equal(g_coarse[coarse_idx], g_fine[coarse_idx * 5])
    assert np.allclose(g_coarse, g_fine[::5], rtol=0, atol=1e-12 * np.sum(w) * 10)


@settings(max_examples=60, deadline=None)
@given(
    pi=pi_st(),
    h1=st.lists(st.floats(-8.0, 8.0), min_size=0, max_size=30),
    h2=st.lists(st.floats(-8.0, 8.0), min_size=0, max_size=30),
    tail=inputs_st,
    top=st.floats(8.0, 10.0),
    up=st.booleans(),
)
def test_wiping_out_by_global_extremum(pi, h1, h2, tail, top, up):
    # After an extremum larger in magnitude than everything before, the history is wiped out:
    # every play state is (+-)max(M - r, 0) whatever came before, so the tails are equal exactly.
    r, w = pi
    m = top if up else -top
    a = ReferencePI(r, w).run(h1 + [m] + tail)
    b = ReferencePI(r, w).run(h2 + [m] + tail)
    assert np.array_equal(a[len(h1):], b[len(h2):])


@settings(max_examples=60, deadline=None)
@given(
    pi=pi_st(),
    history=st.lists(st.floats(-10.0, 10.0), min_size=1, max_size=30),
    frac=st.tuples(st.floats(0, 1), st.floats(0, 1), st.floats(0, 1)),
    tail=inputs_st,
)
def test_wiping_out_of_a_minor_loop(pi, history, frac, tail):
    # From the last value a, the inner loop a -> M1 -> m1 -> M2 with a <= m1 <= M1 <= M2 leaves the
    # same states as going a -> M2 directly: the smaller extrema M1, m1 are wiped out by M2 (exact).
    r, w = pi
    a = history[-1]
    m2 = a + (10.0 - a) * frac[0]
    m1_hi = a + (m2 - a) * frac[1]
    m1_lo = a + (m1_hi - a) * frac[2]
    direct = ReferencePI(r, w).run(history + [m2] + tail)
    looped = ReferencePI(r, w).run(history + [m1_hi, m1_lo, m2] + tail)
    n = len(history)
    assert np.array_equal(direct[n:], looped[n + 2:])


@settings(max_examples=60, deadline=None)
@given(pi=pi_st(), u=inputs_st)
def test_output_bounds(pi, u):
    # From rest, |play(u)[k]| <= max_{m<=k} |u[m]|, hence |Gamma(u)[k]| <= sum|w| max_{m<=k} |u[m]|;
    # slack 1e-12 relative for the rounding of the weighted sum (<= n ulps)
    r, w = pi
    p = ReferencePI(r, w)
    s = p.plays(u)
    peak = np.maximum.accumulate(np.abs(u))
    assert np.all(np.abs(s) <= peak[:, None])  # exact: a selection of u -/+ r, clipped toward u
    p.reset()
    g = p.run(u)
    assert np.all(np.abs(g) <= np.sum(np.abs(w)) * peak * (1 + 1e-12) + 1e-300)


# ----------------------------------------------------------------------------------------------
# inverse PI
# ----------------------------------------------------------------------------------------------

# Round-trip tolerance 1e-9 (the figure) on |u| <= 10: the composition is exact in exact
# arithmetic; rounding of the weights/thresholds formulas and of the sums is ~1e-14 here.
ROUND_TRIP = 1e-9


@settings(max_examples=80, deadline=None)
@given(pi=pi_st(), u=inputs_st)
def test_inverse_round_trip_random(pi, u):
    r, w = pi
    p = ReferencePI(r, w)
    inv = p.inverse()  # built at rest: its states are zero too
    y = p.run(u)
    assert np.max(np.abs(inv.run(y) - u)) <= ROUND_TRIP
    p.reset()
    inv.reset()
    assert np.max(np.abs(p.run(inv.run(y)) - y)) <= ROUND_TRIP * max(1.0, np.max(np.abs(y)))


# (seeds 2-5, about 0.8 s each in this numpy reference, under pytest --full)
@pytest.mark.parametrize("seed", [0, 1, *(pytest.param(s, marks=pytest.mark.slow) for s in range(2, 6))])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_inverse_round_trip_sine_fixed_seeds(seed, sign):
    rng = np.random.default_rng(seed)
    r = np.concatenate([[0.0], np.sort(rng.uniform(0.1, 9.0, 14))])
    w = sign * np.concatenate([[rng.uniform(0.5, 2.0)], rng.uniform(0.0, 0.5, 14)])
    t = np.arange(20000) * 5e-5
    u = 9.0 * np.sin(2 * np.pi * 3.0 * t) * np.exp(-t) + rng.normal(0, 0.3, t.size)
    p = ReferencePI(r, w)
    assert np.max(np.abs(p.inverse().run(p.run(u)) - u)) <= ROUND_TRIP


def test_inverse_with_negative_hysteron_weight():
    # mixed signs are invertible as long as every partial sum keeps the sign of w_0
    r, w = [0.0, 1.0, 2.0], [1.0, -0.3, 0.2]
    u = np.random.default_rng(3).uniform(-5, 5, 500)
    p = ReferencePI(r, w)
    assert np.max(np.abs(p.inverse().run(p.run(u)) - u)) <= ROUND_TRIP


def test_inverse_negative_as_a_whole():
    # P = -Q: P^-1(y) = Q^-1(-y) (derivation in ReferencePI.inverse); same thresholds, weights of P^-1
    # are minus those of Q^-1 (rounding: the same formulas with negated operands: exact)
    r = [0.0, 0.7, 1.5, 3.0]
    w = np.array([1.2, 0.4, 0.25, 0.1])
    y = np.random.default_rng(4).uniform(-8, 8, 400)
    p_inv = ReferencePI(r, -w).inverse()
    q_inv = ReferencePI(r, w).inverse()
    assert np.array_equal(p_inv.thresholds, q_inv.thresholds)
    assert np.array_equal(p_inv.weights, -q_inv.weights)
    assert np.max(np.abs(p_inv.run(y) - q_inv.run(-y))) <= 1e-12 * 8 * np.sum(np.abs(q_inv.weights))


def test_inverse_of_inverse_is_the_operator():
    # relative 1e-12: a handful of roundings in the two formula passes
    r = np.array([0.0, 0.5, 1.2, 2.0, 4.0])
    w = np.array([0.9, 0.3, 0.2, 0.15, 0.05])
    for s in (1.0, -1.0):
        back = ReferencePI(r, s * w).inverse().inverse()
        assert np.allclose(back.thresholds, r, rtol=1e-12, atol=0)
        assert np.allclose(back.weights, s * w, rtol=1e-12, atol=0)


def test_inverse_kuhnen_formulas_by_hand():
    # two hysterons, by hand: w'_0 = 1/2, w'_1 = -1 / ((2 + 1) * 2), r'_1 = 2 * (1 - 0) = 2
    inv = ReferencePI([0.0, 1.0], [2.0, 1.0]).inverse()
    assert inv.thresholds.tolist() == [0.0, 2.0]
    assert inv.weights.tolist() == [0.5, -1.0 / 6.0]


def test_inverse_from_a_non_zero_state():
    # the inverse built mid-run starts in the state consistent with the operator's history
    rng = np.random.default_rng(5)
    r, w = [0.0, 0.8, 2.0, 3.5], [1.0, 0.5, 0.3, 0.2]
    u = rng.uniform(-9, 9, 600)
    p = ReferencePI(r, w)
    p.run(u[:300])
    inv = p.inverse()
    y = p.run(u[300:])
    assert np.max(np.abs(inv.run(y) - u[300:])) <= ROUND_TRIP


@pytest.mark.parametrize(
    "r, w, msg",
    [
        ([0.5, 1.0], [1.0, 0.5], "first threshold must be 0"),
        ([0.0, 1.0], [0.0, 0.5], "linear weight w_0 is 0"),
        ([0.0, 1.0, 2.0], [1.0, -1.0, 0.5], "partial sum w_0 \\+ ... \\+ w_1"),
        ([0.0, 1.0], [1.0, -1.5], "partial sum"),
    ],
)
def test_inverse_not_invertible(r, w, msg):
    with pytest.raises(ModelError, match="not invertible.*" + msg):
        ReferencePI(r, w).inverse()


# ----------------------------------------------------------------------------------------------
# linear dynamics and the plant
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("key", TRANSFERS)
def test_discretisation_matches_continuous_step(paper, key):
    # The reference's step response at t_k = k Ts equals the continuous step response:
    # * vs the mpmath partial-fraction truth (40 digits): 1e-12 relative to the peak (observed ~2e-14;
    #   expm of a balanced, O(0.2)-norm matrix is accurate to a few ulps, the recursion adds ~N ulps
    #   damped by the poles);
    # * vs scipy.signal.step on the TF: 1e-9 relative (scipy's own realisation is less well scaled).
    tr = paper.dynamics[key]
    ad, bd, c = discretise(tr.num, tr.den, paper.sample_time)
    n = 4000  # 0.2 s: many periods of the ~500 Hz resonance and well into the decay
    x = np.zeros(ad.shape[0])
    out = np.empty(n)
    for k in range(n):
        out[k] = c[0] @ x
        x = ad @ x + bd[:, 0]
    t = np.arange(n) * paper.sample_time
    truth = step_response(tr.num, tr.den, t)
    peak = np.max(np.abs(truth))
    assert np.max(np.abs(out - truth)) <= 1e-12 * peak
    _, ys = signal.step((tr.num, tr.den), T=t)
    assert np.max(np.abs(out - ys)) <= 1e-9 * peak


def test_step_response_closed_forms_agree_with_residues():
    # the mpmath residue formula vs the textbook closed forms: 1e-13 (float64 evaluation of the
    # closed forms; exp/cos/sin are accurate to ~1 ulp)
    t = np.linspace(0, 0.01, 501)
    assert np.allclose(step_response([2000.0], [1.0, 2000.0], t), first_order_step(2000.0, t),
                       rtol=0, atol=1e-13)
    wn, z = 3000.0, 0.05
    assert np.allclose(step_response([wn * wn], [1.0, 2 * z * wn, wn * wn], t),
                       second_order_step(wn, z, t), rtol=0, atol=1e-13)


def test_exact_zoh_response_by_hand():
    # first order, a = 1/Ts * ln 2: the discrete pole is exactly 1/2 -> out = 0, 1/2, 3/4, 7/8, ...
    dt = 1e-3
    a = np.log(2.0) / dt
    out = exact_zoh_response([a], [1.0, a], np.ones(6), dt)
    assert np.allclose(out, [0, 0.5, 0.75, 0.875, 0.9375, 0.96875], rtol=0, atol=1e-14)


def test_plant_structure(paper):
    # With U = 0 and a force step on one axis, y = -s_yj D_yj[F_j], z = -s_zj D_zj[F_j] (Eq. 1);
    # tolerance 1e-12 relative (same discretisation, only the scaling by s differs in rounding)
    n = 2000
    plant = ReferencePlant(paper)
    t = np.arange(n) * paper.sample_time
    for j, name in ((0, "y"), (1, "z")):
        F = np.zeros((n, 2))
        F[:, j] = 10.0
        d = plant.simulate(np.zeros((n, 2)), F)
        for i, out in enumerate("yz"):
            key = out + name
            tr = paper.dynamics[key]
            expect = -paper.compliance[i, j] * 10.0 * step_response(tr.num, tr.den, t)
            assert np.max(np.abs(d[:, i] - expect)) <= 1e-12 * max(1.0, np.max(np.abs(expect)))


def test_plant_timing_gamma_and_continuation(paper):
    rng = np.random.default_rng(6)
    n = 3000
    U = rng.uniform(-10, 10, (n, 2))
    F = rng.normal(0, 5, (n, 2))
    plant = ReferencePlant(paper)
    d = plant.simulate(U, F)
    assert np.array_equal(d[0], [0.0, 0.0])  # delta[0] = C x[0] = 0
    # causality: delta[k] depends on v[0..k-1] only (exact: the same operations up to k)
    U2, F2 = U.copy(), F.copy()
    U2[1500:] = 0.0
    F2[1500:] = 0.0
    d2 = plant.simulate(U2, F2)
    assert np.array_equal(d[:1501], d2[:1501])
    # continuation: two calls with reset=False equal one call (exact: same order of operations)
    plant.simulate(U[:1000], F[:1000])
    rest = plant.simulate(U[1000:], F[1000:], reset=False)
    assert np.array_equal(rest, d[1000:])
    # gamma: the four PIs on their inputs, in TRANSFERS order
    g = plant.gamma(U)
    for t, key in enumerate(TRANSFERS):
        pi = paper.hysteresis[key]
        assert np.array_equal(g[:, t], ReferencePI(pi.thresholds, pi.weights).run(U[:, input_index(key)]))


def test_plant_rejects_bad_shapes(paper):
    plant = ReferencePlant(paper)
    with pytest.raises(PiezoUIOError, match=r"U: expected shape \(N, 2\)"):
        plant.simulate(np.zeros((5, 3)))
    with pytest.raises(PiezoUIOError, match="F: shape"):
        plant.simulate(np.zeros((5, 2)), np.zeros((4, 2)))


HANDWRITTEN = """{
 "format": "piezo_uio.model", "version": 1, "sample_time": 5e-05,
 "units": {"time": "s", "voltage": "V", "displacement": "um", "force": "mN", "compliance": "um/mN"},
 "dynamics": {
  "yy": {"num": [2000], "den": [1, 2000]},
  "yz": {"num": [500], "den": [1, 500]},
  "zy": {"num": [9e6], "den": [1, 300, 9e6]},
  "zz": {"num": [1.25e7], "den": [1, 100, 6.25e6]}
 },
 "compliance": [[0.5, 0.1], [0.05, 0.8]],
 "hysteresis": {
  "yy": {"thresholds": [0], "weights": [1.5]},
  "yz": {"thresholds": [0], "weights": [-0.1]},
  "zy": {"thresholds": [0], "weights": [0.05]},
  "zz": {"thresholds": [0, 2], "weights": [0.5, 0.25]}
 },
 "note": "hand-written: first-order yy, yz; second-order zy, zz (zz with DC gain 2, normalised on load)"
}
"""


def test_handwritten_model_against_exact_zoh(tmp_path):
    # Issue 2 "Done when": the plant on a hand-written model file agrees with an exact ZOH computation
    # to 1e-6 um. The exact side uses the file's raw D (closed-form step responses, superposition of
    # steps) and raw PI weights; the plant uses the normalised model. We assert 1e-9 um (observed
    # ~1e-13: float64 closed forms and a 3000-term convolution), stricter than the 1e-6.
    path = tmp_path / "hand.json"
    path.write_text(HANDWRITTEN)
    model = load_model(path)
    assert model.metadata["normalisation"] == {"zz": 2.0}
    dt = model.sample_time
    n = 3000
    t = np.arange(n) * dt
    U = np.stack([np.where(t < 0.05, 4.0, -3.0), 6.0 * np.sin(2 * np.pi * 40 * t)], axis=1)
    F = np.stack([np.where((t > 0.02) & (t < 0.1), 10.0, 0.0), 5.0 * np.cos(2 * np.pi * 25 * t)],
                 axis=1)
    d = ReferencePlant(model).simulate(U, F)
    s = [[0.5, 0.1], [0.05, 0.8]]
    g_zz = 0.5 * U[:, 1] + 0.25 * play(U[:, 1], 2.0)
    # The file's D_zz has DC gain 2: the gain goes into Gamma_zz (U -> z unchanged); the compliance is
    # physical (um/mN, static deflection per force) and acts through the normalised D_zz.
    v = {
        "yy": 1.5 * U[:, 0] - s[0][0] * F[:, 0],
        "yz": -0.1 * U[:, 1] - s[0][1] * F[:, 1],
        "zy": 0.05 * U[:, 0] - s[1][0] * F[:, 0],
        "zz": 2.0 * g_zz - s[1][1] * F[:, 1],
    }
    steps = {
        "yy": lambda tt: first_order_step(2000.0, tt),
        "yz": lambda tt: first_order_step(500.0, tt),
        "zy": lambda tt: second_order_step(3000.0, 0.05, tt),
        "zz": lambda tt: second_order_step(2500.0, 0.02, tt),
    }
    y = zoh_response_from_step(steps["yy"], v["yy"], dt) + zoh_response_from_step(steps["yz"], v["yz"], dt)
    z = zoh_response_from_step(steps["zy"], v["zy"], dt) + zoh_response_from_step(steps["zz"], v["zz"], dt)
    assert np.max(np.abs(d[:, 0] - y)) <= 1e-9
    assert np.max(np.abs(d[:, 1] - z)) <= 1e-9


def test_paper_plant_against_exact_zoh(paper):
    # The reference plant on the paper model vs the mpmath exact ZOH of each printed D_ij (raw, with
    # its DC gain) driven by the unit-slope PI: 1e-9 um over 1500 samples of random inputs/forces
    # (observed ~1e-12; outputs are tens of um).
    rng = np.random.default_rng(7)
    n = 1500
    U = np.repeat(rng.uniform(-10, 10, (n // 50, 2)), 50, axis=0)
    F = np.repeat(rng.uniform(-20, 20, (n // 30, 2)), 30, axis=0)
    d = ReferencePlant(paper).simulate(U, F)
    plant = ReferencePlant(paper)
    v = plant.inputs(U, F)
    expect = np.zeros((n, 2))
    for t, key in enumerate(TRANSFERS):
        num, den = EQ5_AS_PRINTED[key]
        gain = paper.metadata["normalisation"][key]
        # v is in normalised units (Gamma carries the gain): D_raw[v / gain] = D_normalised[v]
        expect[:, 0 if key[0] == "y" else 1] += exact_zoh_response(num, den, v[:, t] / gain,
                                                                   paper.sample_time)
    assert np.max(np.abs(d - expect)) <= 1e-9


# ----------------------------------------------------------------------------------------------
# the paper model
# ----------------------------------------------------------------------------------------------

DC_EQ5 = {"yy": 5.52, "yz": -0.325, "zy": -0.0713, "zz": 4.98}


def test_paper_dynamics_normalised_and_gains_recorded(paper):
    assert paper.metadata["eq5_reconstructed"] is True
    assert "reconstruction" in paper.metadata["source"]
    for key in TRANSFERS:
        assert paper.dynamics[key].dc_gain == pytest.approx(1.0, rel=1e-12, abs=0)  # invariant
        num, den = EQ5_AS_PRINTED[key]
        assert paper.metadata["normalisation"][key] == num[-1] / den[-1]
        # the DESIGN.md figures, to their printed 3 significant digits
        assert paper.metadata["normalisation"][key] == pytest.approx(DC_EQ5[key], rel=1e-3)


def test_paper_dynamics_figures(paper):
    # DESIGN.md's numbers for Eq. 5 (to the precision they are quoted)
    res = {}
    for key in TRANSFERS:
        p = paper.dynamics[key].poles()
        assert np.all(p.real < 0)
        cplx = p[np.abs(p.imag) > 0]
        wn = np.abs(cplx[0])
        zeta = -cplx[0].real / wn
        res[key] = wn / (2 * np.pi)
        assert 0.005 - 1e-4 <= zeta <= 0.01 + 1e-4
        real = p[p.imag == 0].real
        assert real.size == 1 and 52 - 0.5 <= -real[0] / (2 * np.pi) <= 470 + 0.5
    assert res["yy"] == pytest.approx(505, abs=2)
    assert res["zz"] == pytest.approx(445, abs=2)
    z = paper.dynamics["zy"].zeros()
    assert np.max(z.real) == pytest.approx(3082, abs=2)
    assert max(abs(c) for n, d in EQ5_AS_PRINTED.values() for c in n + d) == pytest.approx(1.641e11)
    # "C B_F,d about 5e-3 um/mN at Ts = 50 us" (DESIGN.md) is the continuous first Markov parameter
    # times Ts: C B s_yy Ts, with C B = num[0] / den[0] of the normalised D (relative degree one)
    for key, i in (("yy", 0), ("zz", 1)):
        tr = paper.dynamics[key]
        cb_ts = tr.num[0] / tr.den[0] * paper.compliance[i, i] * paper.sample_time
        assert 4e-3 < cb_ts < 6e-3
    # The exact ZOH C Bd is larger (1.26e-2 um/mN for yy): between the zeros at -4000 and -60000
    # rad/s D_yy behaves like 1/s^2 near 1/Ts = 2e4 rad/s, so C A B Ts^2 / 2 outweighs C B Ts.
    # C Bd = step response at t = Ts; pinned here (1e-12 relative) so that designs can rely on it.
    ad, bd, c = discretise(paper.dynamics["yy"].num, paper.dynamics["yy"].den, paper.sample_time)
    cbd = float(c[0] @ bd[:, 0])
    truth = step_response(paper.dynamics["yy"].num, paper.dynamics["yy"].den, [paper.sample_time])[0]
    assert cbd == pytest.approx(truth, rel=1e-12)
    assert 1.2e-2 < cbd * paper.compliance[0, 0] < 1.3e-2


def test_paper_compliance(paper):
    assert paper.compliance.tolist() == [[0.80, 0.03], [0.02, 1.00]]


@pytest.mark.parametrize("key", TRANSFERS)
def test_paper_static_gain_and_hysteresis(paper, key):
    pi = paper.hysteresis[key]
    assert len(pi) == 15
    assert np.allclose(pi.thresholds, 10.0 * np.arange(15) / 15, rtol=0, atol=1e-15)
    gain = paper.metadata["normalisation"][key]
    assert np.all(np.sign(pi.weights) == np.sign(gain))  # Gamma carries the sign of the gain
    m10 = loop_metrics(pi.thresholds, pi.weights, 10.0)
    m5 = loop_metrics(pi.thresholds, pi.weights, 5.0)
    # static gain: slope through the turning points of the +-10 V loop = DC gain of Eq. 5, 1e-12
    # relative (a few roundings in the scaling and the weighted sums)
    assert m10["slope"] == pytest.approx(gain, rel=1e-12)
    if key in ("yy", "zz"):  # "about 15 %"
        assert 0.14 <= m10["hysteresis"] <= 0.16 and 0.14 <= m5["hysteresis"] <= 0.16
    else:  # "nearly linear", about 2 %
        assert 0.01 <= m10["hysteresis"] <= 0.03 and 0.01 <= m5["hysteresis"] <= 0.03


def test_loop_metrics_rate_independent(paper):
    # the figures do not depend on the sampling of the sine (exact: same turning points)
    pi = paper.hysteresis["yy"]
    a = loop_metrics(pi.thresholds, pi.weights, 10.0, samples_per_period=400)
    b = loop_metrics(pi.thresholds, pi.weights, 10.0, samples_per_period=4000)
    assert a == b
