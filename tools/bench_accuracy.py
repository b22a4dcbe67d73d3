#!/usr/bin/env python3
"""Accuracy benchmark: identify -> design -> estimate with default options on a lab-like
plant that the tests do not tune to, and the issue's target figures.

The plant is :class:`piezo_uio.sim.labsim.LabPlant` with perturbed parameters (different dynamics,
compliance, hysteresis densities and creep from the test plant, see PERTURBED) and another noise seed;
the calibration logs follow the recommended protocol (piezo_uio.identification.excitation; --frequency, --periods,
--hold shorten it). Printed per axis (y / z): null-force max error outside 30 ms after each voltage
step [mN], force tracking RMS (pushes at U = 0) [mN], voltage sines + pushes together RMS [mN], the
direct compliance error [%], and whether design refused. Targets: null max <= 0.5, tracking RMS <= 0.05,
combined RMS <= 0.4 mN, compliance within 2 %.

    python tools/bench_accuracy.py                          # default pipeline (class chosen by identify)
    python tools/bench_accuracy.py --classes pi,api+creep,preisach+creep   # one pipeline per class
    python tools/bench_accuracy.py --truth                  # the lab's own hysteresis as the front end

Not a test: nothing is asserted, figures are printed (and written as JSON with --json).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np

#: the benchmark plant: every parameter moved from labsim.LAB_DEFAULTS (the test plant)
PERTURBED = {
    "freq_scale": 0.985,
    "damping_scale": 1.4,
    "real_pole_scale": 1.06,
    "compliance": [[0.91, 0.028], [0.031, 0.97]],
    "density": {"yy": (0.25, 3.5), "yz": (0.05, 4.5), "zy": (0.03, 3.5), "zz": (0.19, 4.5)},
    "preisach": {"yy": (1.2, 0.4, 0.1, 1.1, 0.4), "yz": (0.9, -0.2, 0.1, 1.4, 0.3),
                 "zy": (1.1, 0.2, -0.15, 1.6, 0.25), "zz": (1.0, -0.5, 0.25, 1.1, 0.35)},
    "preisach_share": {"yy": 0.12, "yz": 0.08, "zy": 0.1, "zz": 0.09},
    "quadratic": {"yy": 0.0035, "yz": 0.0, "zy": 0.0, "zz": 0.0015},
    "creep": (0.03, 0.002, 40.0, 16),
}


def run_pipeline(logs, plant, hysteresis="auto", truth=False, echo=print, python_front_end=False) -> dict:
    from piezo_uio.errors import DesignError
    from piezo_uio.identification.identify import identify_model
    from piezo_uio.logs import read_log
    from piezo_uio.observer.design import design_observer
    from piezo_uio.runtime.plant import Estimator
    from piezo_uio.sim.labsim import LOG_NAMES, VALIDATION_NAMES, _step_times
    from piezo_uio.sim.scenarios import metrics

    t0 = time.time()
    kw = {} if hysteresis == "auto" else {"hysteresis": hysteresis}
    model, report = identify_model(*(logs[k] for k in LOG_NAMES), **kw)
    out = {"classes": hysteresis, "chosen": {k: v.get("class", "pi") for k, v in report["hysteresis"].items()},
           "identify_s": time.time() - t0}
    S_true = plant.compliance
    S = np.asarray(model.compliance)
    out["compliance_error_pct"] = (100 * (S - S_true) / S_true).tolist()
    try:
        obs = design_observer(model)
    except DesignError as e:
        out["design"] = f"refused: {e}"
        return out
    out["design"] = f"ok ({obs.method})"
    res = {}
    for name in VALIDATION_NAMES:
        ch = read_log(logs[name])
        if truth:
            F_hat = _truth_front_end(obs, model, plant, ch)
        elif python_front_end:
            from piezo_uio.hysteresis.front_end import front_end
            from piezo_uio.reference.runtime_form import run_runtime_form

            F_hat = run_runtime_form(obs, ch.delta, front_end(model).run(ch.U))["F_hat"]
        else:
            F_hat = Estimator(obs, model).run(ch.U, ch.delta).F_hat
        steps = _step_times(ch.U, model.sample_time, ch.t) if name == "null_force" else []
        res[name] = metrics(ch.t, ch.F, F_hat, steps)
    out["metrics"] = res
    return out


def _truth_front_end(obs, model, plant, ch):
    """The designed observer's linear part fed with the lab's own hysteresis (scaled to the model's
    unit-DC D): what the pipeline gives with a perfect hysteresis model."""
    from piezo_uio.reference.runtime_form import run_runtime_form

    g = plant.hysteresis(ch.U)
    return run_runtime_form(obs, ch.delta, g)["F_hat"]


def summary_lines(r) -> list[str]:
    L = [f"hysteresis classes {r['classes']}: chosen " + ", ".join(f"{k} {v}" for k, v in r["chosen"].items())
         + f"; identify {r['identify_s']:.0f} s; design {r['design']}"]
    ce = np.asarray(r["compliance_error_pct"])
    L.append(f"  compliance error s_yy {ce[0, 0]:+.2f} %, s_zz {ce[1, 1]:+.2f} % (cross s_yz {ce[0, 1]:+.1f} %, "
             f"s_zy {ce[1, 0]:+.1f} %)   target: direct within 2 %")
    if "metrics" in r:
        m = r["metrics"]
        nf, pu, co = m["null_force"]["max_excluding"], m["pushes"]["rms"], m["combined"]["rms"]
        L.append(f"  null-force max outside 30 ms after steps  {nf[0]:.3f} / {nf[1]:.3f} mN   target <= 0.5")
        L.append(f"  force tracking RMS (pushes)              {pu[0]:.3f} / {pu[1]:.3f} mN   target <= 0.05")
        L.append(f"  voltage sines + pushes RMS               {co[0]:.3f} / {co[1]:.3f} mN   target <= 0.4")
    return L


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--classes", default="auto",
                    help="'auto' (identify's default choice) or a comma list: one pipeline per class, e.g. "
                         "pi,pi+creep,api+creep,preisach+creep")
    ap.add_argument("--seed", type=int, default=7, help="noise seed of the logs (the tests use 0)")
    ap.add_argument("--test-plant", action="store_true", help="the test plant (LAB_DEFAULTS) instead of PERTURBED")
    ap.add_argument("--frequency", type=float, default=0.2, help="decaying sine [Hz] (protocol: 0.1)")
    ap.add_argument("--periods", type=float, default=5.0)
    ap.add_argument("--hold", type=float, default=1.0, help="held steps [s] (protocol: 1.5)")
    ap.add_argument("--truth", action="store_true", help="also: the observer on the lab's own hysteresis")
    ap.add_argument("--python-front-end", action="store_true",
                    help="run the identified Gamma with the numpy reference (piezo_uio.hysteresis) and the "
                         "observer's linear part with the runtime, instead of the compiled Estimator")
    ap.add_argument("--out", help="folder for the logs (default: a temporary folder)")
    ap.add_argument("--json", help="write the figures as JSON")
    a = ap.parse_args(argv)

    from piezo_uio.sim.labsim import LabPlant, write_lab_logs

    plant = LabPlant({} if a.test_plant else PERTURBED)
    tmp = None
    out = a.out
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="bench_accuracy_")
        out = tmp.name
    t0 = time.time()
    logs = write_lab_logs(os.path.join(out, "lab_logs"), seed=a.seed, plant=plant, sine_frequency=a.frequency,
                          sine_periods=a.periods, hold=a.hold)
    print(f"lab-like plant ({'test plant' if a.test_plant else 'perturbed, not the test plant'}, seed {a.seed}): "
          f"logs written in {time.time() - t0:.0f} s; calibration: decaying sine {a.frequency:g} Hz x "
          f"{a.periods:g} periods, holds {a.hold:g} s", flush=True)
    results = []
    for cls in ([a.classes] if a.classes == "auto" else a.classes.split(",")):
        r = run_pipeline(logs, plant, cls, truth=False, python_front_end=a.python_front_end)
        results.append(r)
        print("\n".join(summary_lines(r)), flush=True)
    if a.truth:
        r = run_pipeline(logs, plant, "pi", truth=True)
        r["classes"] = "truth (the lab's own hysteresis into the observer designed on the pi model)"
        results.append(r)
        print("\n".join(summary_lines(r)), flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(results, f, indent=1)
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
