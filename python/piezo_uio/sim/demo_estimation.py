"""The force-estimation part of ``piezo-uio demo``: the paper's Figs. 5 and 6 in simulation.

On the built-in model, with 5 nm RMS sensor noise and a plant whose every resonance is 1 % higher and
damping 30 % higher than the observer's model (and, for reference, the exact plant): (a) null force
under a series of voltage steps on both axes (Fig. 5); (b) zero voltage and smooth pushes on both axes,
10 mN rising in 0.3 s (Fig. 6). Every method runs on the C++ runtime (piezo_uio.runtime.plant.Estimator).
"""

from __future__ import annotations

import os
from typing import Callable

import numpy as np

from piezo_uio.model.model import Model
from piezo_uio.observer.design import design_observer
from piezo_uio.runtime.plant import Estimator
from piezo_uio.sim import scenarios

NOISE_RMS = 0.005  #: [um] sensor noise of the demo
METHODS = ("uio", "inverse", "kalman")
#: the paper's experimental figures (Figs. 5 and 6), printed beside ours
PAPER_FIGURES = "paper (experiment): null-force error 0.8 / 0.55 mN, transient peaks above 1 / 0.6 mN"


def run_methods(model: Model, methods=METHODS, noise_rms: float = NOISE_RMS, seed: int = 0) -> dict:
    """Every method on both experiments and both plants -> nested dict of metrics and signals."""
    Ts = model.sample_time
    plants = {"exact": model, "mismatched": scenarios.mismatched_model(model)}
    exps = (scenarios.fig5_null_force(Ts), scenarios.fig6_pushes(Ts))
    observers = {m: design_observer(model, method=m, noise_rms=noise_rms) for m in methods}
    out: dict = {"experiments": {e["name"]: e for e in exps}, "results": {}}
    for p_name, true in plants.items():
        for i, exp in enumerate(exps):
            lab = scenarios.simulate_lab(true, exp, noise_rms=noise_rms, seed=seed + i, observer_model=model)
            for m, obs in observers.items():
                F_hat = Estimator(obs, model).run(exp["U"], lab["delta"], with_state=False).F_hat
                met = scenarios.metrics(exp["t"], exp["F"], F_hat, exp["step_times"])
                out["results"][(p_name, exp["name"], m)] = {"metrics": met, "F_hat": F_hat}
    return out


def summary_lines(res: dict, methods=METHODS) -> list[str]:
    r = res["results"]
    lines = [f"Force estimation (5 nm RMS noise), mN per axis y / z. {PAPER_FIGURES}.",
             "  plant       method    null-force max  (excl. 30 ms after steps)   tracking RMS    tracking max"]
    for p in ("exact", "mismatched"):
        for m in methods:
            nf = r[(p, "null_force", m)]["metrics"]
            tr = r[(p, _track_name(res), m)]["metrics"]
            lines.append(f"  {p:10s}  {m:8s}  {nf['max'][0]:6.3f} / {nf['max'][1]:6.3f}  "
                         f"({nf['max_excluding'][0]:6.3f} / {nf['max_excluding'][1]:6.3f})           "
                         f"{tr['rms'][0]:6.3f} / {tr['rms'][1]:6.3f}  {tr['max'][0]:6.3f} / {tr['max'][1]:6.3f}")
    lines.append("  uio and inverse coincide: in discrete time an invertible 2x2 force path has exactly one left "
                 "inverse, so the UIO's output injection K never acts (docs/observer_design_notes.md).")
    return lines


def _track_name(res: dict) -> str:
    return [n for n in res["experiments"] if n != "null_force"][0]


def estimation_demo(out_dir: str, model: Model, echo: Callable[[str], None] = print) -> list[str]:
    from piezo_uio.plots import save_force_estimates

    res = run_methods(model)
    for line in summary_lines(res):
        echo(line)
    files = []
    for exp_name, fname, title in (("null_force", "fig5_null_force.png", "Null force under voltage steps (Fig. 5)"),
                                   (_track_name(res), "fig6_pushes.png", "Pushes at zero voltage (Fig. 6)")):
        exp = res["experiments"][exp_name]
        est = {m: res["results"][("mismatched", exp_name, m)]["F_hat"] for m in METHODS}
        files.append(save_force_estimates(os.path.join(out_dir, fname), exp["t"], exp["F"], est,
                                          title=f"{title}: mismatched plant, 5 nm RMS noise",
                                          marks=np.asarray(exp["step_times"]), U=exp["U"],
                                          reference_label="applied force (simulated)"))
    return files
