"""The figures read like the paper's (issue 14): coinciding methods are one legend entry, a zero
reference is not in the legend, the voltages are shown, the reference is named, Fig. 2 explains its
settled gain."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_uio import plots


@pytest.fixture
def captured(monkeypatch):
    figs = []

    def keep(fig, path, layout=True):
        figs.append(fig)
        return path

    monkeypatch.setattr(plots, "_save", keep)
    return figs


def _legend(ax):
    leg = ax.get_legend()
    return [t.get_text() for t in leg.get_texts()] if leg else []


def test_force_figure_legend_names_only_visible_lines(captured):
    t = np.arange(1000) * 5e-5
    rng = np.random.default_rng(0)
    a = rng.normal(size=(1000, 2)) * 0.01
    est = {"uio": a, "inverse": a + 1e-12, "kalman": a * 2}
    U = np.zeros((1000, 2))
    U[500:, 0] = 5.0
    plots.save_force_estimates("x.png", t, np.zeros((1000, 2)), est, U=U, reference_label="applied force")
    fig = captured[-1]
    axes = fig.axes
    assert _legend(axes[0]) == ["kalman", "uio = inverse (identical estimates)"]
    assert "zero throughout" in axes[0].get_title()
    # zero reference: no error row (it would repeat the estimate); the voltage row instead
    assert len(axes) == 4 and axes[2].get_ylabel() == "voltage [V]" and _legend(axes[2]) == ["Uy", "Uz"]
    # a reference that is not zero is drawn, named first; methods that differ by more than 1e-6 mN stay apart
    F = np.zeros((1000, 2))
    F[300:, :] = 2.0
    est2 = {"uio": a, "inverse": a + 1e-3}
    plots.save_force_estimates("y.png", t, F, est2, U=np.zeros((1000, 2)))
    axes = captured[-1].axes
    assert _legend(axes[0]) == ["force sensor (reference)", "inverse", "uio"]
    assert len(axes) == 4 and axes[2].get_ylabel().startswith("estimate - reference")  # no all-zero voltage row


def test_step_figure_zoom_and_note(captured):
    from piezo_uio.model.loader import load_model
    from piezo_uio.sim.demo import _eq5_gains, calibration_experiments, step_gain_note

    model = load_model("paper")
    res = calibration_experiments(model)
    note = step_gain_note(model, res)
    final = float(np.mean(res["steps"]["Uy"][-len(res["steps"]["Uy"]) // 10:, 0]))
    assert f"{final:.1f} um" in note and "27.6 um" in note  # 5.52 um/V x 5 V
    plots.save_step_responses("s.png", res["t_step"], res["steps"], 5.0, zoom_s=0.02,
                              reference_gains=_eq5_gains(model), note=note)
    fig = captured[-1]
    ax = fig.axes[0]
    assert ax.get_xlim()[1] < 25  # ms: the first 20 ms, not the whole 300
    # one legend for the figure, off the data; the figures of each panel in its title
    legends = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    assert any("Eq. 5 DC gain" in s for s in legends) and ax.get_legend() is None
    assert "Eq. 5: 27.6 um" in ax.get_title()
    # the whole response in its own panel under the zoom (no inset over the data), with units
    whole = fig.axes[2]
    assert whole.get_xlim()[1] > 250 and "[um]" in whole.get_ylabel() and "[ms]" in whole.get_xlabel()
    assert not ax.child_axes


def test_hysteresis_figure_measured_dots_model_line_and_residuals(captured):
    u = 5 * np.sin(np.linspace(0, 4 * np.pi, 2000))
    model = np.column_stack([4 * u, -0.1 * u])
    meas = model + 0.01 * np.random.default_rng(0).standard_normal(model.shape)
    plots.save_hysteresis_loops("h.png", {"Uy": u, "Uz": u}, {"Uy": model, "Uz": model},
                                measured={"Uy": meas, "Uz": meas}, title="Hysteresis: measured and identified "
                                "everett+creep", residuals=True)
    fig = captured[-1]
    assert "everett+creep" in fig._suptitle.get_text()
    loop = fig.axes[0]
    m_line, model_line = loop.get_lines()[:2]
    assert m_line.get_linestyle() == "None" and m_line.get_marker() == "."  # measured: dots
    assert model_line.get_linestyle() == "-" and model_line.get_zorder() > m_line.get_zorder()  # model on top
    res = fig.axes[2]  # the residual under the loop of y against Uy
    assert "residual" in res.get_title() and "RMS" in res.get_title() and "[um]" in res.get_ylabel()
    assert len(fig.axes) == 8


def test_force_figure_draws_the_estimate_over_the_reference(captured):
    t = np.arange(2000) * 5e-5
    F = 0.05 * np.random.default_rng(1).standard_normal((2000, 2))  # a noisy sensor at null force
    plots.save_force_estimates("n.png", t, F, {"uio": np.zeros((2000, 2))})
    ax = captured[-1].axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    assert lines["uio"].get_zorder() > lines["force sensor (reference)"].get_zorder()


def test_envelope_keeps_every_peak_and_gap_in_time_order():
    """A long series is drawn as its per-bin minima and maxima: the extremes of the whole series, a
    one-sample spike and a run of NaN (a gap) survive; a short series is drawn as it is."""
    n = 100_003  # (not a multiple of the bin size: the tail is kept as it is)
    t = np.arange(n) * 5e-5
    y = np.sin(2 * np.pi * 3 * t) + 0.01 * np.random.default_rng(0).standard_normal(n)
    y[54_321] = 7.0  # a spike
    y[70_000:71_000] = np.nan  # a gap longer than a bin
    tx, yx = plots.envelope(t, y, bins=2500)
    assert tx.size <= 2 * 2500 + n // 2500 + 1
    assert np.all(np.diff(tx) >= 0)  # time order (a sample twice where a bin is flat or all NaN)
    assert np.nanmax(yx) == 7.0 and np.nanmin(yx) == np.nanmin(y)
    assert t[54_321] in tx
    inside = (tx >= t[70_000]) & (tx < t[71_000])
    assert inside.any() and np.all(np.isnan(yx[inside]))
    assert tx[-1] == t[-1] and tx[0] < t[41]  # the ends are drawn (bins of 41 samples)
    ts, ys = plots.envelope(t[:4000], y[:4000], bins=2500)  # short: unchanged
    assert ts is not None and np.array_equal(ys, y[:4000])
