"""Identification (piezo_uio.identification.identify): PI fit on real data, recovery inside the model class, log checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from piezo_uio.errors import LogError
from piezo_uio.identification.identify import identify_from_chunks, identify_model
from piezo_uio.identification.pi_fit import fit_prandtl_ishlinskii
from piezo_uio.identification.report import format_identification_report
from piezo_uio.logs import LogChunk, write_log_csv
from piezo_uio.model.model import TRANSFERS
from piezo_uio.model.paper import paper_model
from piezo_uio.runtime.plant import Plant

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
REAL = DATA / "smarthysteresis_v150_1hz.csv"


# ------------------------------------------------------------------------------------------ real data
@pytest.mark.skipif(not REAL.exists(), reason=f"real hysteresis data not found ({REAL.name} in ../shared/data)")
def test_pi_fit_generalises_on_the_real_loop():
    d = np.loadtxt(REAL, delimiter=",", usecols=(1, 2, 3))
    t, y, u = d.T
    onset = np.flatnonzero(np.abs(u) > 1e-9)[0]
    # the sine starts with a jump 0 -> -87 V (a ringing transient): the fit window starts at the first
    # turning point of the voltage after the onset; the PI itself runs from rest over all samples
    du = np.diff(u[onset:])
    first_peak = onset + 1 + int(np.flatnonzero(np.sign(du[1:]) != np.sign(du[:-1]))[0])
    t1 = t[first_peak]
    fit_mask = (t >= t1) & (t < t1 + 3.0)  # 3 periods of the 1 Hz sine
    pred_mask = t >= t1 + 3.0
    f = fit_prandtl_ishlinskii(u, y, n_hysterons=15, mask=fit_mask)
    assert len(f.weights) == 15 and np.all(f.weights >= 0)
    fit = f.error(u, y, fit_mask)
    pred = f.error(u, y, pred_mask)
    rng = np.ptp(y[t >= t[onset]])
    pred_pct = 100 * pred["rms"] / rng
    print(f"real loop: fit {100 * fit['rms'] / rng:.3f} %, prediction {pred_pct:.3f} % RMS of range "
          f"({rng:.2f} um), offset {f.offset:.3f} um")
    assert pred_pct <= 0.3
    assert f.predict(u).shape == u.shape
    assert isinstance(f.operator.run(np.zeros(3)), np.ndarray)


def test_pi_fit_negative_transfer_and_api():
    m = paper_model()
    pi = m.hysteresis["zy"]
    u = 10 * np.sin(np.linspace(0, 2.5 * np.pi, 4000))
    from piezo_uio import _core

    y = _core.PrandtlIshlinskii(np.asarray(pi.thresholds), np.asarray(pi.weights)).run(u) + 0.3
    # (the paper's PI has uniform thresholds: given, so that the truth is inside the fitted class)
    f = fit_prandtl_ishlinskii(u, y, n_hysterons=15, thresholds=pi.thresholds)
    assert f.sign == -1 and np.all(f.weights <= 0)
    np.testing.assert_allclose(f.weights, pi.weights, rtol=1e-6, atol=1e-9)
    assert abs(f.offset - 0.3) < 1e-9
    assert f.params.weights.shape == (15,)


# --------------------------------------------------------------------------------- inside the model class
def _model_class_chunks(noise=0.001, seed=0):
    # the paper model with its PIs on identify's threshold grid for a 10 V sine (pi_thresholds: denser
    # near 0 than the paper's 10 k / 15): the truth inside the identified class
    from piezo_uio.identification.hysteresis_fit import pi_thresholds
    from piezo_uio.model.model import Model

    d = paper_model().to_dict()
    for key in TRANSFERS:
        d["hysteresis"][key]["thresholds"] = [float(x) for x in pi_thresholds(10.0, 15)]
    m = Model.from_dict(d)
    Ts = m.sample_time
    rng = np.random.default_rng(seed)

    def mk(U, F=None):
        n = U.shape[0]
        d = Plant(m).simulate(U, F if F is not None else np.zeros_like(U))
        d = d + noise * rng.standard_normal((n, 2))
        return LogChunk(t=np.arange(n) * Ts, U=U, delta=d, F=F, first_row=0)

    ch = {}
    for j, ax in enumerate("yz"):
        U = np.zeros((int(0.1 / Ts), 2))
        U[200:, j] = 5.0
        ch["step_" + ax] = mk(U)
        f = 0.5
        t = np.arange(int(1.25 / f / Ts)) * Ts
        U = np.zeros((t.size, 2))
        U[:, j] = 10 * np.sin(2 * np.pi * f * t)  # 10 V: the grid of the truth's thresholds
        ch["sine_" + ax] = mk(U)
        t = np.arange(int(1.0 / Ts)) * Ts
        F = np.zeros((t.size, 2))
        F[:, j] = 10 * np.clip(1.5 * np.sin(np.pi * t), 0, 1)
        ch["push_" + ax] = mk(np.zeros_like(F), F)
    return m, ch


@pytest.fixture(scope="module")
def model_class_fit():
    m, ch = _model_class_chunks()
    # order 3: the one identify's comparison of 3 and 4 chooses here (the same fits; the comparison
    # itself is test_identify_selection's subject)
    model, report = identify_from_chunks(ch, order=3)
    return m, model, report


def test_recovers_known_parameters_inside_the_model_class(model_class_fit):
    true, ident, report = model_class_fit
    print(format_identification_report(report))
    for key in TRANSFERS:
        # resonance within 0.2 %
        pt = np.roots(true.dynamics[key].den)
        pi_ = np.roots(ident.dynamics[key].den)
        wt = np.abs(pt[pt.imag > 0])[0]
        wi = np.abs(pi_[pi_.imag > 0])[0]
        assert abs(wi / wt - 1) < 2e-3, (key, wi, wt)
        # PI weights within 1 %: per weight for the direct transfers; for the nearly linear cross
        # transfers (hysteron weights ~1e-3 of the linear one) within 1 % of the operator's total weight
        w_t = np.asarray(true.hysteresis[key].weights)
        w_i = np.asarray(ident.hysteresis[key].weights)
        np.testing.assert_allclose(ident.hysteresis[key].thresholds, true.hysteresis[key].thresholds, rtol=1e-12)
        if key in ("yy", "zz"):
            assert np.max(np.abs(w_i - w_t) / np.abs(w_t)) < 0.01, key
        else:
            assert np.max(np.abs(w_i - w_t)) < 0.01 * np.sum(np.abs(w_t)), key
            assert abs(w_i[0] / w_t[0] - 1) < 0.01, key
    np.testing.assert_allclose(ident.compliance, true.compliance, rtol=0.01)
    # the model file carries the report
    meta = ident.metadata["identification"]
    assert meta["order"] == 3 and meta["hysteresis"]["yy"]["n_hysterons"] == 15  # PI 15: a single period (no selection)
    assert set(meta["dynamics"]) == set(TRANSFERS)


def test_armax_and_output_error_are_both_reported(model_class_fit):
    _, _, report = model_class_fit
    for key in TRANSFERS:
        d = report["dynamics"][key]
        assert d["armax"]["fit_pct"] is not None and d["oe"]["fit_pct"] > 95.0
        assert d["chosen"] in ("armax", "oe")
    text = format_identification_report(report)
    assert "ARMAX" in text and "OE" in text and "s_yy" in text


# ---------------------------------------------------------------------------------------- log checks
@pytest.fixture(scope="module")
def log_files(tmp_path_factory):
    _, ch = _model_class_chunks()
    d = tmp_path_factory.mktemp("cal")
    paths = {}
    for k, c in ch.items():
        paths[k] = str(d / f"{k}.csv")
        write_log_csv(paths[k], c, digits=10)
    return paths


def _args(p, **swap):
    names = ("step_y", "step_z", "sine_y", "sine_z", "push_y", "push_z")
    return [p[swap.get(n, n)] for n in names]


@pytest.mark.parametrize("swap, words", [
    ({"step_y": "step_z"}, ["step_z.csv", "step-y"]),
    ({"sine_z": "sine_y"}, ["sine_y.csv", "quasistatic-z"]),  # (the option's name, --quasistatic-z)
    ({"push_y": "push_z"}, ["push_z.csv", "push-y"]),
    ({"push_y": "step_y"}, ["step_y.csv", "force"]),
    ({"sine_y": "step_y"}, ["step_y.csv", "sine"]),
    ({"step_y": "sine_y"}, ["sine_y.csv", "step"]),
])
def test_wrong_log_is_refused_naming_the_file(log_files, swap, words):
    with pytest.raises(LogError) as exc:
        identify_model(*_args(log_files, **swap))
    msg = str(exc.value)
    for w in words:
        assert w in msg, msg


def test_short_step_log_is_refused(tmp_path):
    U = np.zeros((300, 2))
    U[100:, 0] = 5.0
    c = LogChunk(t=np.arange(300) * 5e-5, U=U, delta=np.cumsum(U, axis=0) * 1e-3, F=None, first_row=0)
    p = tmp_path / "short.csv"
    write_log_csv(p, c)
    from piezo_uio.identification.checks import check_step_log
    from piezo_uio.logs import read_log

    with pytest.raises(LogError, match="ms after the step"):
        check_step_log(read_log(p), "y", str(p))
