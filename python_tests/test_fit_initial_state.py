"""The hysteresis fit without a demagnetised start: the initial memory state and the sensor offset
fitted, the held-out selection, the public ``piezo_uio.fit_hysteresis`` and the measured loop."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import piezo_uio
from piezo_uio.errors import PiezoUIOError
from piezo_uio.hysteresis.front_end import build_operator
from piezo_uio.hysteresis.initial_state import excursion, gamma_from
from piezo_uio.identification import hysteresis_fit as hf
from piezo_uio.identification.excitation import quasistatic_profile
from piezo_uio.identification.pi_fit import fit_prandtl_ishlinskii
from piezo_uio.model.hysteresis_params import CreepParams, EverettParams, PIParams

TS = 1e-3
TOOLS = Path(__file__).resolve().parents[1] / "tools"
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def _pi_truth(A=6.0, n=10):
    """A PI on the fit's own thresholds for a log of largest |u| = A (inside the class)."""
    r = hf.pi_thresholds(A, n)
    return PIParams(r, np.r_[3.0, 0.5 * np.exp(-r[1:] / 2.0)])


def _remanent_log(v_before=-4.0, rest=0.5, periods=5):
    """A quasi-static log that starts at rest after an earlier excursion to ``v_before`` the log does
    not contain: (u, y) of a PI truth, y = Gamma from that state (the sensor's zero at the
    demagnetised displacement)."""
    u = np.r_[np.zeros(int(rest / TS)), quasistatic_profile(TS, amplitude=6.0, frequency=0.5, periods=periods,
                                                             hold=0.0)]
    truth = _pi_truth(float(np.max(np.abs(u))))
    op = build_operator(truth)
    op.run(excursion(0.0, v_before))
    return u, op.run(u), truth


def test_the_initial_state_is_fitted_not_taken_from_the_rest_level():
    u, y, truth = _remanent_log()
    fit = piezo_uio.fit_hysteresis(u, y, TS, classes="pi", sizes={"pi": (10,)})
    # the truth is in the class (same thresholds): the remanent displacement at rest and the offset are
    # recovered to 1e-3 um (bounded scalar search of the excursion, xatol 0.012 V), the weights to 1e-3;
    # a log at rest gets no offset (its rest level is the remanence, not the loop's centre)
    rem_true = float(gamma_from(truth, TS, u[:1], -4.0)[0])
    assert abs(rem_true) > 0.5  # a remanence worth finding
    assert abs(fit.remanent - rem_true) < 1e-3 and fit.offset == 0.0
    np.testing.assert_allclose(fit.params.weights, truth.weights, rtol=1e-3, atol=1e-3)
    e = fit.predict(u) - y
    assert np.sqrt(np.mean(e ** 2)) < 1e-3 * np.ptp(y)
    # a demagnetised start cannot explain the rest level and the loop at once (the parent behaviour)
    demag = piezo_uio.fit_hysteresis(u, y, TS, classes="pi", sizes={"pi": (10,)}, initial_state="demagnetised")
    assert demag.rms > 20 * fit.rms


def test_the_table_scores_the_returned_model_exactly(monkeypatch):
    """(a): the table's held-out RMS of a creep candidate is the error of the model it returns (its
    operator run over the log), not that of the last least-squares pass."""
    u, _, pi = _remanent_log()
    truth = PIParams(pi.thresholds, pi.weights, CreepParams(list(hf.CREEP_TAUS), [0.03, 0.02, 0.01]))
    # a lag the class does not have makes the creep fit iterate to a model that differs from its last pass
    import scipy.signal

    y = scipy.signal.lfilter([0.2], [1, -0.8], build_operator(truth, TS).run(u))
    captured = {}
    real = hf.fit_class

    def spy(cols, yr, kind, size, creep, sign, fit_rows, offset_col, ts):
        out = real(cols, yr, kind, size, creep, sign, fit_rows, offset_col, ts)
        captured.setdefault("first", (out, fit_rows.copy(), cols.rows.copy()))
        return out

    monkeypatch.setattr(hf, "fit_class", spy)
    fit = hf.fit_hysteresis(u, y, TS, classes="pi+creep", sizes={"pi": (10,)}, initial_state="demagnetised")
    (params, off, pred_last_pass), fit_rows, rows = captured["first"]
    model = gamma_from(params, TS, u, 0.0)[rows] + off
    exc = (rows >= hf.rest_samples(u)) & ~hf._after_steps(u, TS)[rows]
    runs = np.r_[np.full(hf.rest_samples(u), -1), hf._runs(u[hf.rest_samples(u):])][rows]
    held = exc & (runs % 3 == 1)
    want = float(np.sqrt(np.mean((model - y[rows])[held] ** 2)))
    last_pass = float(np.sqrt(np.mean((pred_last_pass - y[rows])[held] ** 2)))
    assert abs(fit.table[0]["heldout_rms_um"] - want) < 1e-12 * max(want, 1.0)
    assert abs(last_pass - want) > 1e-6  # the two differ here: the test can tell them apart


def test_a_creep_mode_on_its_bound_is_refused_unless_it_wins_everywhere():
    """(b): a lag the model does not have (y lags Gamma by ~4 ms) drives the 10 ms creep mode to its gain
    bound; that candidate is refused (with the reason) unless it wins on every held-out run."""
    import scipy.signal

    u, _, truth = _remanent_log()
    y = scipy.signal.lfilter([0.2], [1, -0.8], build_operator(truth).run(u))
    fit = piezo_uio.fit_hysteresis(u, y, TS, classes="pi+*", sizes={"pi": (10,)})
    rows = {r["class"]: r for r in fit.table}
    bound = rows["pi+creep"]
    assert bound.get("creep_on_bound_s") == [0.01]
    won = (all(a < b for a, b in zip(bound["heldout_runs_um"], rows["pi"]["heldout_runs_um"]))
           and bound["heldout_rms_um"] < 0.95 * rows["pi"]["heldout_rms_um"])
    assert ("refused" in bound) == (not won)
    assert fit.name == ("pi+creep" if won else "pi")
    table = "\n".join(hf.format_class_table({"yy": fit.table}))
    assert ("creep gain on its bound" in table) == (not won)


def test_the_heldout_part_is_a_quarter_or_more_of_the_excitation_with_several_reversals():
    """(c): on 3 periods of a sine after a rest and a voltage jump (the measured loop's shape), the
    held-out part is whole runs of the excitation, >= 25 % of its samples, >= 2 runs."""
    t = np.arange(int(3.0 / TS)) * TS
    u = np.r_[np.zeros(500), 150 * np.sin(2 * np.pi * t - np.arcsin(87 / 150))]
    y = build_operator(_pi_truth(float(np.max(np.abs(u))))).run(u)
    fit = piezo_uio.fit_hysteresis(u, y, TS, classes="pi", sizes={"pi": (10,)})
    assert fit.info["heldout_fraction"] >= 0.25
    assert "7 monotone runs" in fit.info["selection"]  # the rest and the jump are not runs


def test_the_reported_rms_is_over_the_excitation_only():
    """(d): noise at rest does not enter the reported RMS (it would make the fit look better)."""
    u, y, _ = _remanent_log(rest=5.0)
    rng = np.random.default_rng(1)
    y = y + 0.05 * rng.standard_normal(y.size) * (np.arange(y.size) >= hf.rest_samples(u))
    fit = piezo_uio.fit_hysteresis(u, y, TS, classes="pi", sizes={"pi": (10,)})
    # 0.05 um of noise on the excitation: the RMS is that noise (within 10 %: 5e3 samples), not diluted
    # by the 5000 quiet rest samples (which would give ~0.05 * sqrt(0.5))
    assert 0.045 < fit.rms < 0.055


def test_the_fit_works_on_a_voltage_and_displacement_pair_alone():
    """(e): no D(s), no compliance: y = Gamma(u) (the table in um only)."""
    u, y, _ = _remanent_log()
    fit = piezo_uio.fit_hysteresis(u, y, TS)
    assert fit.name in hf.DEFAULT_CLASSES and fit.rms < 0.01 * np.ptp(y)
    assert all(r["heldout_rms_mN"] is None for r in fit.table)
    assert fit.predict(u).shape == u.shape


def test_a_coarsely_sampled_sine_is_fitted_and_errors_name_the_function():
    """(f): 50 samples per period is a sine, not a series of steps; messages start with the function."""
    u = 6.0 * np.sin(2 * np.pi * np.arange(400) / 50)
    y = build_operator(_pi_truth(float(np.max(np.abs(u))))).run(u)
    fit = piezo_uio.fit_hysteresis(u, y, 1e-3, classes="pi", sizes={"pi": (10,)})
    assert fit.rms < 1e-6 * np.ptp(y)
    with pytest.raises(PiezoUIOError, match=r"^fit_hysteresis: u and y must be 1-D"):
        piezo_uio.fit_hysteresis(u, y[:-1], 1e-3)
    with pytest.raises(PiezoUIOError, match=r"^fit_hysteresis: sample_time"):
        piezo_uio.fit_hysteresis(u, y, 0.0)
    with pytest.raises(PiezoUIOError, match=r"^fit_hysteresis: the direct compliance"):
        piezo_uio.fit_hysteresis(u, y, 1e-3, compliance=-1.0)
    with pytest.raises(PiezoUIOError, match=r"^fit_hysteresis: initial_state"):
        piezo_uio.fit_hysteresis(u, y, 1e-3, initial_state="zero")
    with pytest.raises(PiezoUIOError, match=r"^fit_hysteresis: dynamics"):
        piezo_uio.fit_hysteresis(u, y, 1e-3, dynamics="D")


def test_fit_prandtl_ishlinskii_and_identify_fit_a_pi_the_same_way():
    """(g): one PI fit behaviour: the public PI fit is the identify fit of the class pi (offset and
    initial state fitted alike)."""
    u, y, _ = _remanent_log()
    a = fit_prandtl_ishlinskii(u, y, n_hysterons=10, sample_time=TS)
    b = hf.fit_hysteresis(u, y, TS, classes="pi", sizes={"pi": (10,)}, compliance=1.0)
    np.testing.assert_array_equal(a.params.weights, b.params.weights)
    assert a.offset == b.offset and a.excursion == b.excursion and a.remanent == b.remanent
    # the compiled operator starts in the fitted state too
    np.testing.assert_allclose(a.operator.run(u) + a.offset, a.predict(u), atol=1e-9)
    import piezo_uio.identification.identify as ident

    assert "baseline" not in (ident.__doc__ or "") and "offset" in (hf.__doc__ or "")


def test_a_log_in_the_everett_class_from_a_remanent_start():
    u, _, _ = _remanent_log()
    edges = np.linspace(u.min(), u.max(), 9)
    ii, jj = np.tril_indices(8)
    c = 0.5 * (edges[:-1] + edges[1:])
    truth = EverettParams(edges, 0.5 * np.exp(-(c[ii] - c[jj]) / 3.0), linear=3.0)
    op = build_operator(truth)
    op.run(excursion(0.0, 5.0))
    y = op.run(u)
    fit = piezo_uio.fit_hysteresis(u, y, TS, classes="everett", sizes={"everett": (8,)})
    # in the class: the prediction over the whole log from the fitted state within 1 % of the range
    # (the smoothing penalty's bias; measured 0.2 %)
    e = fit.predict(u) - y
    assert np.sqrt(np.mean(e ** 2)) < 0.01 * np.ptp(y)
    assert fit.excursion > 0


REAL = DATA / "smarthysteresis_v150_1hz.csv"


@pytest.mark.skipif(not REAL.exists(), reason=f"the measured loop is not there ({REAL.name} in ../shared/data)")
@pytest.mark.parametrize("classes, target", [("pi", 0.35), (None, 0.17)])
def test_the_measured_loop_generalises(classes, target):
    """fit_hysteresis on the log up to 3 periods of the sine (the rest included), .predict over the
    whole log, RMS on the remaining 3.7 periods in % of peak-to-peak: the automatic choice <= 0.17 %
    (measured 0.148 %, everett 24; noise floor about 0.12 %); pi <= 0.35 % (the issue's target; measured
    0.348 %, 15 hysterons on thresholds denser near 0, r_k = A (k / n)^1.55; 0.359 % on uniform ones): the
    rest level is explained by the initial state alone (no free offset: on the lab simulator a free
    offset traded off against the remanence and biased the identified model by 0.7 um); with a free
    offset (fit_offset=True) pi gives 0.30 %."""
    sys.path.insert(0, str(TOOLS))
    import measured_loop

    t, u, y = measured_loop.load(DATA)
    end, scored = measured_loop.split(t, u)
    fit = piezo_uio.fit_hysteresis(u[:end], y[:end], float(np.median(np.diff(t))), classes=classes)
    pct = measured_loop.score(fit, u, y, scored)
    print(f"measured loop, {classes or 'auto'} -> {fit.name} {fit.size}: {pct:.3f} %")
    assert pct <= target
    # the rest level is explained by the remanent state, not by the offset (rest mean -1.68 um)
    assert abs(fit.remanent + fit.offset - float(np.mean(y[:hf.rest_samples(u)]))) < 0.1
