"""piezo_uio.identification.hysteresis_fit: every class fitted, the class chosen by held-out error in mN."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_uio.errors import PiezoUIOError
from piezo_uio.hysteresis.front_end import build_operator
from piezo_uio.hysteresis.preisach import preisach_centres
from piezo_uio.identification.excitation import quasistatic_profile
from piezo_uio.identification.hysteresis_fit import (
    CREEP_TAUS,
    fit_hysteresis,
    heldout_mask,
    parse_classes,
    pi_thresholds,
)
from piezo_uio.model.hysteresis_params import CreepParams, PIParams, PreisachParams

TS = 1e-3  # coarse, to keep the logs short; the method does not depend on it
NUM, DEN = [1.0], [1 / 2000.0, 1.0]  # D = 1 / (1 + s / 2000): unit DC gain, fast


def _log(seed=0):
    u = quasistatic_profile(TS, amplitude=6.0, frequency=0.5, periods=5, hold=0.6)
    return u


def _through_d(g):
    import scipy.signal

    from piezo_uio.reference.plant import (
        ReferencePlant,  # noqa: F401  (the same discretisation as identify)
        discretise,
    )

    ad, bd, c = discretise(NUM, DEN, TS)
    b, a = scipy.signal.ss2tf(ad, bd.reshape(-1, 1), c.reshape(1, -1), np.zeros((1, 1)))
    return scipy.signal.lfilter(np.asarray(b).reshape(-1), a, g)


def test_heldout_mask_takes_every_third_monotone_run():
    u = _log()
    m = heldout_mask(u)
    assert 0.15 < m.mean() < 0.35
    # the held-out part is made of whole runs: it changes only where du changes sign (or at a hold)
    ch = np.flatnonzero(np.diff(m.astype(int)) != 0)
    assert ch.size >= 4


def test_a_preisach_truth_is_recovered_and_chosen():
    u = _log()
    N = 12
    edges = np.linspace(u.min(), u.max(), N + 1)
    assert not np.any(preisach_centres(edges) == 0)
    ii, jj = np.tril_indices(N)
    c = preisach_centres(edges)
    # an asymmetric, non-diagonal density: no classical PI is this
    mu = 0.4 * np.exp(-(c[ii] - c[jj]) / 3.0) * (1 + 0.5 * np.tanh(c[ii] + c[jj]))
    truth = PreisachParams(edges, mu, linear=4.0)
    y = _through_d(build_operator(truth).run(u)) + 2.5  # a sensor offset at rest
    # (a sensor zero away from the demagnetised displacement: the offset asked for explicitly)
    fit = fit_hysteresis(u, y, TS, dynamics=(NUM, DEN), compliance=0.8, classes=("pi", "preisach"),
                         sizes={"pi": (15,), "preisach": (12,)}, fit_offset=True)
    assert fit.name == "preisach" and fit.size == 12
    # the sensor offset is fitted (the rest level is not taken for the loop's centre), within 0.03 um: the
    # bias of the ridge penalty (measured 0.016 um from the demagnetised start too); no remanence found
    assert fit.at_rest and abs(fit.offset - 2.5) < 0.03 and abs(fit.remanent) < 0.02
    rows = {r["class"]: r for r in fit.table}
    # exact but for the bias of the ridge penalty (1e-4 relative; measured 0.016 mN): << the PI's error
    # (measured 0.062 mN with the offset and the initial state fitted, 0.016 when the rest level was
    # taken as the offset: the penalty's bias now also moves the offset)
    assert rows["preisach"]["heldout_rms_mN"] < 0.08
    assert rows["pi"]["heldout_rms_mN"] > 5 * rows["preisach"]["heldout_rms_mN"]
    np.testing.assert_allclose(fit.params.linear, 4.0, rtol=0.02)


def test_creep_is_fitted_and_chosen_when_present():
    u = _log()
    r = pi_thresholds(6.0, 10)  # (the fit's own thresholds: the truth inside the class)
    w = np.r_[3.0, 0.4 * np.exp(-r[1:] / 2.0)]
    gains = [0.02, 0.015, 0.01]
    truth = PIParams(r, w, CreepParams(list(CREEP_TAUS), gains))
    y = _through_d(build_operator(truth, TS).run(u))
    fit = fit_hysteresis(u, y, TS, dynamics=(NUM, DEN), compliance=1.0, classes="pi+*", sizes={"pi": (10,)})
    assert fit.name == "pi+creep"
    np.testing.assert_allclose(fit.params.creep.gains, gains, atol=2e-4)
    rows = {x["class"]: x for x in fit.table}
    assert rows["pi"]["heldout_rms_mN"] > 10 * rows["pi+creep"]["heldout_rms_mN"]


def test_a_log_not_at_rest_gets_a_fitted_offset():
    u = _log()[400:]  # starts inside the first held step (rest: samples 0..249)
    r = pi_thresholds(6.0, 10)  # (the fit's own thresholds: the truth inside the class)
    truth = PIParams(r, np.r_[3.0, 0.2 * np.ones(9)])
    y = _through_d(build_operator(truth).run(u)) - 1.25
    fit = fit_hysteresis(u, y, TS, dynamics=(NUM, DEN), compliance=1.0, classes="pi", sizes={"pi": (10,)})
    assert not fit.at_rest
    assert abs(fit.offset + 1.25) < 1e-6


def test_bad_input():
    with pytest.raises(PiezoUIOError, match="unknown class 'bouc'"):
        parse_classes("pi,bouc")
    assert parse_classes("preisach+*") == ("preisach", "preisach+creep")
    u = np.zeros(500)
    u[50:] = 1.0
    with pytest.raises(PiezoUIOError, match="no turning point"):
        fit_hysteresis(u, u.copy(), TS, dynamics=(NUM, DEN), compliance=1.0, classes="pi")
    with pytest.raises(PiezoUIOError, match="compliance"):
        fit_hysteresis(_log(), _log(), TS, dynamics=(NUM, DEN), compliance=0.0)
