#!/usr/bin/env python3
"""Identify, design and smoother accuracy: identify -> design -> estimate with the default options on
lab-simulator logs of several seeds and sensor cut-offs, causal observer beside ``estimate --smooth``.

    PYTHONPATH=python python3 tools/bench_identify_smooth.py [--seeds 0 1 2] [--cutoffs 1500 1200] [--out DIR]

For each (sensor cut-off, seed): the lab logs (``labsim.write_lab_logs``, LabPlant with that sensor
cut-off), ``identify`` with the defaults (order / estimator chosen), ``design`` with the defaults
(method auto), and on the validation logs the causal estimate and the smoothed one. Prints the chosen
candidate, max |invariant zero|, the design method, and per log the errors (mN, y / z): null-force max
outside 30 ms after every voltage step, force RMS on the pushes and on the combined log. A last table
does the same on the demo scenario (paper model, 5 nm noise) with the paper's observer. No timing.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile

import numpy as np


def lab_case(out, seed, cutoff):
    from piezo_uio.identification.identify import identify_model
    from piezo_uio.logs import read_log
    from piezo_uio.observer.design import DesignError, design_observer
    from piezo_uio.observer.smoother import SmootherModel
    from piezo_uio.pipeline.smooth import smooth_arrays
    from piezo_uio.runtime.plant import Estimator
    from piezo_uio.sim.labsim import LOG_NAMES, VALIDATION_NAMES, LabPlant, _step_times, write_lab_logs
    from piezo_uio.sim.scenarios import metrics

    plant = LabPlant({"sensor_cutoff_hz": float(cutoff)})
    logs = write_lab_logs(os.path.join(out, f"fc{cutoff}_s{seed}"), seed=seed, plant=plant)
    model, rep = identify_model(*(logs[k] for k in LOG_NAMES))
    sel = rep["selection"]
    c = sel["candidates"][sel["chosen"]]
    line = (f"fc {cutoff:6.0f} Hz seed {seed}: order {c['order']} {c['method']}"
            f"{' LHP ' + ','.join(c['constrained']) if c['constrained'] else ''}, fit {c['fit_pct']:.3f} %, "
            f"max |z| {c['max_zero_abs']:.4f}, invertible {c['invertible']}, warnings {len(rep['warnings'])}")
    try:
        obs = design_observer(model)
    except DesignError as exc:
        print(line + f"; design REFUSED: {exc}")
        return None
    line += f"; design: {obs.method}"
    sp_err = 100 * np.max(np.abs((np.asarray(model.compliance) - plant.compliance) / plant.compliance))
    print(line + f"; compliance max error {sp_err:.2f} %")
    sm = SmootherModel(obs, model)
    rows = {}
    for name in VALIDATION_NAMES:
        ch = read_log(logs[name])
        steps = _step_times(ch.U, model.sample_time, ch.t) if name == "null_force" else []
        causal = Estimator(obs, model).run(ch.U, ch.delta).F_hat
        smooth = smooth_arrays(sm, ch.U, ch.delta)["F_hat"]
        rows[name] = (metrics(ch.t, ch.F, causal, steps), metrics(ch.t, ch.F, smooth, steps))
    for name, (a, b) in rows.items():
        key = "max_excluding" if name == "null_force" else "rms"
        print(f"    {name:10s} {key:13s} causal {a[key][0]:7.4f} / {a[key][1]:7.4f}   "
              f"smoothed {b[key][0]:7.4f} / {b[key][1]:7.4f}")
    return rows


def demo_case():
    from piezo_uio.model.paper import paper_model
    from piezo_uio.observer.design import design_observer
    from piezo_uio.observer.smoother import SmootherModel
    from piezo_uio.pipeline.smooth import smooth_arrays
    from piezo_uio.runtime.plant import Estimator
    from piezo_uio.sim.scenarios import fig5_null_force, fig6_pushes, metrics, simulate_lab

    m = paper_model()
    Ts = m.sample_time
    print("demo scenario (paper model, 5 nm noise, seed 0), mN y / z:")
    for method in ("uio", "kalman"):
        obs = design_observer(m, method=method)
        sm = SmootherModel(obs, m)
        for sc in (fig5_null_force(Ts), fig6_pushes(Ts)):
            lab = simulate_lab(m, sc, seed=0)
            a = metrics(sc["t"], sc["F"], Estimator(obs, m).run(sc["U"], lab["delta"]).F_hat, sc["step_times"])
            b = metrics(sc["t"], sc["F"], smooth_arrays(sm, sc["U"], lab["delta"])["F_hat"], sc["step_times"])
            for key in ("max", "rms"):
                print(f"    {method:6s} {sc['name']:10s} {key:4s} causal {a[key][0]:7.4f} / {a[key][1]:7.4f}   "
                      f"smoothed {b[key][0]:7.4f} / {b[key][1]:7.4f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--cutoffs", type=float, nargs="+", default=[1500.0, 1200.0])
    ap.add_argument("--out", help="folder for the lab logs (default: a temporary folder)")
    ap.add_argument("--no-demo", action="store_true")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = a.out or tmp
        for fc in a.cutoffs:
            for s in a.seeds:
                lab_case(out, s, int(fc))
                sys.stdout.flush()
    if not a.no_demo:
        demo_case()
    return 0


if __name__ == "__main__":
    sys.exit(main())
