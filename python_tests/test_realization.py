"""The well-conditioned realisation of D(s) and its exact ZOH discretisation (realization.py)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from piezo_uio.errors import ModelError
from piezo_uio.model.loader import load_model
from piezo_uio.model.model import TRANSFERS
from piezo_uio.model.realization import (
    discretize,
    frequency_response,
    normalized_transfer,
    realize,
    realize_transfer,
)
from piezo_uio.reference.plant import step_response

ROW = {"yy": 0, "yz": 0, "zy": 1, "zz": 1}


@pytest.fixture(scope="module")
def paper():
    return load_model("paper")


def _tf(num, den, s):
    return np.polyval(num, s) / np.polyval(den, s)


def _check_block(num, den, A, b, c):
    f = np.logspace(0, np.log10(2e4), 400)
    s = 2j * np.pi * f
    got = frequency_response(A, b[:, None], c[None, :], np.zeros((1, 1)), s)[:, 0, 0]
    ref = _tf(num, den, s)
    # 1e-9: both sides are evaluated in double precision; polyval of coefficients up to 3e10 at
    # |s| up to 1.3e5 loses ~1e-12, the 3x3 solve near the 505 Hz peak (gain ~80) ~1e-13
    np.testing.assert_array_less(np.abs(got - ref) / np.abs(ref), 1e-9)
    # DC gain: D_ij normalised to exactly 1 (1e-12: one 3x3 solve in double)
    dc = c @ np.linalg.solve(-A, b)
    assert abs(dc - 1.0) < 1e-12


def test_blocks_reproduce_each_transfer(paper):
    r = realize(paper)
    assert r.A.shape == (12, 12) and r.B.shape == (12, 4) and r.C.shape == (2, 12)
    for t, key in enumerate(TRANSFERS):
        sl = r.blocks[t]
        num, den = normalized_transfer(paper.dynamics[key].num, paper.dynamics[key].den)
        # block structure: column t drives block t only, block t feeds its row only
        assert np.all(r.B[:, t][np.arange(12) < sl.start] == 0) and np.all(r.B[sl.stop:, t] == 0)
        assert np.all(r.C[1 - ROW[key], sl] == 0)
        off = np.ones(12, dtype=bool)
        off[sl] = False
        assert np.all(r.A[sl][:, off] == 0)
        _check_block(num, den, r.A[sl, sl], r.B[sl, t], r.C[ROW[key], sl])


def test_full_realisation_is_the_2x2_transfer(paper):
    r = realize(paper)
    f = np.logspace(0, np.log10(2e4), 200)
    s = 2j * np.pi * f
    G = frequency_response(r.A, r.B, r.C, np.zeros((2, 4)), s)
    for t, key in enumerate(TRANSFERS):
        ref = paper.dynamics[key](s)
        np.testing.assert_array_less(np.abs(G[:, ROW[key], t] - ref) / np.abs(ref), 1e-9)  # as above
        assert np.all(G[:, 1 - ROW[key], t] == 0)


def test_modal_form_is_well_scaled(paper):
    r = realize(paper)
    # balanced modes: input and output weights of every block within a factor 10 of each other,
    # and no entry near the 1e11 of the canonical coefficients
    assert np.max(np.abs(r.A)) < 1e4  # the fastest pole, 2953 rad/s, sets the scale
    for t, key in enumerate(TRANSFERS):
        sl = r.blocks[t]
        nb, nc = np.linalg.norm(r.B[sl, t]), np.linalg.norm(r.C[ROW[key], sl])
        assert 0.1 < nb / nc < 10


def test_repeated_poles_use_the_balanced_fallback():
    # (s + 1000)^2 (s^2 + 60 s + 9e6): a double real pole makes the modal form singular
    den = np.polymul(np.polymul([1, 1000.0], [1, 1000.0]), [1, 60.0, 9e6])
    num = np.array([2.0, 3e3, 9e12]) * 1.0
    A, b, c = realize_transfer(num, den, "test")
    n, d = normalized_transfer(num, den)
    _check_block(n, d, A, b, c)


def test_improper_or_zero_dc_is_refused():
    with pytest.raises(ModelError, match="strictly proper"):
        realize_transfer([1.0, 2.0], [1.0, 2.0], "yy")
    with pytest.raises(ModelError, match="DC gain"):
        realize_transfer([1.0, 0.0], [1.0, 2.0, 3.0], "yy")


def test_discrete_step_equals_continuous_step(paper):
    d = discretize(paper)
    Ts = paper.sample_time
    K = 400  # 20 ms: ten periods of the ~500 Hz ringing, the whole fast part of the response
    t = np.arange(K) * Ts
    for tix, key in enumerate(TRANSFERS):
        sl = d.blocks[tix]
        Ad, bd, c = d.Ad[sl, sl], d.Bd[sl, tix], d.C[ROW[key], sl]
        x = np.zeros(Ad.shape[0])
        y = np.empty(K)
        for k in range(K):
            y[k] = c @ x
            x = Ad @ x + bd
        ref = step_response(paper.dynamics[key].num, paper.dynamics[key].den, t)
        # 1e-10 of the peak: ZOH is exact for a step, the only error is double rounding through
        # 400 steps of a 3x3 recursion (mpmath reference at 40 digits)
        assert np.max(np.abs(y - ref)) < 1e-10 * np.max(np.abs(ref))


def test_blockwise_zoh_equals_zoh_of_the_whole_system(paper):
    r = realize(paper)
    d = discretize(paper, r)
    n = r.n
    M = np.zeros((n + 4, n + 4))
    M[:n, :n] = r.A * paper.sample_time
    M[:n, n:] = r.B * paper.sample_time
    eM = scipy.linalg.expm(M)
    # 1e-13: same exponential, computed on the blocks or on the whole block-diagonal matrix
    np.testing.assert_allclose(d.Ad, eM[:n, :n], atol=1e-13)
    np.testing.assert_allclose(d.Bd, eM[:n, n:], atol=1e-13)
    np.testing.assert_array_equal(d.BF, d.Bd @ d.E)
    np.testing.assert_array_equal(d.Bw, d.Bd)


def test_observability_is_full_on_this_realisation(paper):
    r = realize(paper)
    n = r.n
    nA = np.linalg.norm(r.A, 2)
    # PBH: [A - lam I; C] has full column rank at every eigenvalue; its smallest singular value,
    # relative to |A|, is far above rounding (1e-3 measured; 1e-6 leaves margin)
    for lam in np.linalg.eigvals(r.A):
        sv = np.linalg.svd(np.vstack([r.A - lam * np.eye(n), r.C]), compute_uv=False)
        assert sv[-1] / nA > 1e-6
    # Kalman rank test on the scaled matrix A / |A| (the powers of A itself reach 1e40)
    As = r.A / nA
    O = np.vstack([r.C @ np.linalg.matrix_power(As, i) for i in range(n)])
    assert np.linalg.matrix_rank(O) == 12
    d = discretize(paper)
    Od = np.vstack([d.C @ np.linalg.matrix_power(d.Ad, i) for i in range(n)])
    assert np.linalg.matrix_rank(Od) == 12


def test_cbf_discrete(paper):
    d = discretize(paper)
    CBF = d.C @ d.BF
    Ts = paper.sample_time
    s = paper.compliance
    # independent value: C B_F,d[i, j] = -s_ij * (unit-step response of D_ij at t = Ts)
    for key in TRANSFERS:
        i, j = ROW[key], 0 if key[1] == "y" else 1
        step_ts = step_response(paper.dynamics[key].num, paper.dynamics[key].den, [Ts])[0]
        # 1e-9 relative: exact ZOH vs the mpmath step response
        assert abs(CBF[i, j] + s[i, j] * step_ts) <= 1e-9 * abs(s[i, j] * step_ts)
    # DESIGN.md quotes "about 5e-3 um/mN": that is Ts x the continuous C B (Ts * 124 * 0.8 = 5e-3);
    # the exact value is 2.5x larger because the numerator zero at -4000 rad/s adds the second
    # Markov parameter (Ts^2/2 C A B) within one sample: 1.26e-2 (y), 1.18e-2 (z)
    assert 3e-3 < -CBF[0, 0] < 3e-2 and 3e-3 < -CBF[1, 1] < 3e-2
    assert abs(CBF[0, 1]) < 0.01 * abs(CBF[0, 0]) and abs(CBF[1, 0]) < 0.02 * abs(CBF[1, 1])
