"""``piezo-uio demo``: the paper's experiments in simulation on the built-in model.

Part 1 (calibration, paper Figs. 2 and 3): 5 V steps on each axis and 0.1 Hz, 5 V sines, simulated by the
C++ plant; PNG plots and a printed summary (step overshoot and settling, static gains, hysteresis).
Part 2 (force estimation, paper Figs. 5 and 6) is added by :func:`estimation_demo` when the observer
design is available.
"""

from __future__ import annotations

import os
from typing import Callable

import numpy as np

from piezo_uio.model.model import Model
from piezo_uio.runtime.plant import Plant

STEP_AMPLITUDE = 5.0  #: [V], paper Fig. 2
STEP_DURATION = 0.3  #: [s] (the resonances decay in ~50 ms time constants)
STEP_ZOOM = 0.02  #: [s] shown in Fig. 2's panels (the ~500 Hz ringing; the inset shows the whole response)
SINE_AMPLITUDE = 5.0  #: [V], paper Fig. 3
SINE_FREQUENCY = 0.1  #: [Hz]
SINE_PERIODS = 2


def _step_metrics(t: np.ndarray, y: np.ndarray) -> dict:
    final = float(np.mean(y[-len(y) // 10:]))
    peak = float(y[np.argmax(np.abs(y))])
    overshoot = 100.0 * (peak - final) / final if final != 0 else float("nan")
    band = 0.02 * abs(final)
    outside = np.nonzero(np.abs(y - final) > band)[0]
    settle = float(t[outside[-1]]) if outside.size else 0.0
    return {"final_um": final, "peak_um": peak, "overshoot_pct": overshoot, "settling_2pct_s": settle}


def calibration_experiments(model: Model) -> dict:
    """Simulate Figs. 2 and 3 on ``model`` -> dict of time series and figures."""
    Ts = model.sample_time
    n_step = int(round(STEP_DURATION / Ts))
    t_step = np.arange(n_step) * Ts
    steps = {}
    for j, inp in enumerate(("Uy", "Uz")):
        U = np.zeros((n_step, 2))
        U[:, j] = STEP_AMPLITUDE
        steps[inp] = Plant(model).simulate(U)
    n_sine = int(round(SINE_PERIODS / SINE_FREQUENCY / Ts))
    t_sine = np.arange(n_sine) * Ts
    u = SINE_AMPLITUDE * np.sin(2 * np.pi * SINE_FREQUENCY * t_sine)
    sines, sine_u = {}, {}
    for j, inp in enumerate(("Uy", "Uz")):
        U = np.zeros((n_sine, 2))
        U[:, j] = u
        sines[inp] = Plant(model).simulate(U)
        sine_u[inp] = u
    return {"t_step": t_step, "steps": steps, "t_sine": t_sine, "sine_u": sine_u, "sines": sines}


def _loop_figures(u: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(static gain [um/V], hysteresis [% of peak-to-peak]) of the last period of a loop."""
    half = len(u) // 2
    u2, y2 = u[half:], y[half:]
    gain = (y2[np.argmax(u2)] - y2[np.argmin(u2)]) / (u2.max() - u2.min())
    near0 = np.abs(u2) < 0.02 * np.max(np.abs(u2))
    rising = np.gradient(u2) > 0
    width = abs(np.mean(y2[near0 & rising]) - np.mean(y2[near0 & ~rising])) if near0.any() else 0.0
    return float(gain), float(100.0 * width / (y2.max() - y2.min()))


def calibration_summary(res: dict) -> list[str]:
    lines = [f"Fig. 2: {STEP_AMPLITUDE:g} V steps ({STEP_DURATION * 1e3:g} ms simulated)",
             "  input  output  final [um]  peak [um]  overshoot [%]  settling 2% [ms]"]
    for inp in ("Uy", "Uz"):
        for col, out in enumerate(("y", "z")):
            m = _step_metrics(res["t_step"], res["steps"][inp][:, col])
            lines.append(f"  {inp:5s}  {out:6s}  {m['final_um']:10.3f}  {m['peak_um']:9.3f}  "
                         f"{m['overshoot_pct']:13.1f}  {m['settling_2pct_s'] * 1e3:16.1f}")
    lines.append(f"Fig. 3: {SINE_FREQUENCY:g} Hz, {SINE_AMPLITUDE:g} V sines")
    lines.append("  input  output  static gain [um/V]  hysteresis [% of range]")
    for inp in ("Uy", "Uz"):
        for col, out in enumerate(("y", "z")):
            gain, hyst = _loop_figures(res["sine_u"][inp], res["sines"][inp][:, col])
            lines.append(f"  {inp:5s}  {out:6s}  {gain:18.4f}  {hyst:23.1f}")
    return lines


def _eq5_gains(model: Model) -> dict[str, float]:
    """Eq. 5's DC gains per panel of Fig. 2 ({'yUy': um/V, ...}) from the model's load-time normalisation."""
    norm = (model.metadata or {}).get("normalisation") or {}
    return {f"{key[0]}U{key[1]}": float(g) for key, g in norm.items() if isinstance(g, (int, float))}


def step_gain_note(model: Model, res: dict) -> str:
    """Why a step settles away from Eq. 5's DC gain x amplitude (the note under Fig. 2)."""
    gains = _eq5_gains(model)
    if "yUy" not in gains:
        return ""
    y = res["steps"]["Uy"][:, 0]
    final = float(np.mean(y[-len(y) // 10:]))
    return (f"Why y settles at {final:.1f} um, not {gains['yUy']:.2f} um/V x {STEP_AMPLITUDE:g} V = "
            f"{gains['yUy'] * STEP_AMPLITUDE:.1f} um: D(s) has unit DC gain and the static gain lives in "
            f"the hysteresis Gamma, whose Eq. 5 gain is the slope of the +-10 V loop. A step from rest "
            f"follows Gamma's initial loading curve instead: the hysterons with thresholds above "
            f"{STEP_AMPLITUDE:g} V do not move, the others lag by their threshold.")


def run_demo(out_dir: str, model: Model, echo: Callable[[str], None] = print,
             estimation: Callable[..., list[str]] | None = None) -> list[str]:
    """Run the demo, write PNGs into ``out_dir``, print the summary; returns the files written."""
    from piezo_uio import plots

    os.makedirs(out_dir, exist_ok=True)
    echo(f"piezo-uio demo: built-in model '{model.name or 'paper'}', Ts = {model.sample_time * 1e6:g} us")
    res = calibration_experiments(model)
    files = [
        plots.save_step_responses(os.path.join(out_dir, "fig2_step_responses.png"), res["t_step"], res["steps"],
                                  STEP_AMPLITUDE, title="Step responses (paper Fig. 2), simulated",
                                  zoom_s=STEP_ZOOM, reference_gains=_eq5_gains(model),
                                  note=step_gain_note(model, res)),
        plots.save_hysteresis_loops(os.path.join(out_dir, "fig3_hysteresis.png"), res["sine_u"], res["sines"],
                                    title="Hysteresis at 0.1 Hz (paper Fig. 3), simulated"),
    ]
    for line in calibration_summary(res):
        echo(line)
    if estimation is not None:
        files += estimation(out_dir, model, echo)
    echo("wrote: " + ", ".join(os.path.basename(f) for f in files) + f" in {out_dir}")
    return files
