#!/usr/bin/env python3
"""Time of ``identify`` and of its D(s) step fits, on two fixed cases, and a fingerprint of the result.

    python tools/bench_identify.py [--repeat 3] [--case paper|lab|both|recommended] [--logs DIR]

* ``paper``: the paper model simulated with 1 nm noise (the step, sine and push logs of
  python_tests/test_identify.py's model-class case), identify with its defaults (D(s) orders 3 and 4
  compared, every estimator).
* ``lab``: the lab simulator's calibration logs (seed 0, the quick protocol: 2 Hz sine of 2 periods,
  0.1 s holds), identify with the defaults.

* ``recommended``: the lab simulator's calibration logs (seed 0) with the recommended profiles (what
  ``piezo-uio excitation`` writes by default: a 0.1 Hz decaying sine of 5 periods after 1.5 s holds,
  ~1.13 M samples per quasi-static log), read from CSV as ``piezo-uio identify`` reads them, identify
  with its defaults. Printed for the fastest of ``--repeat`` runs: the wall time of each stage
  (reading, compliance, D(s) step fits, each transfer's Gamma fit, writing the model file), the total
  wall and CPU time (this process and its workers), the seconds of every hysteresis candidate summed
  over the transfers (inside the workers), the chosen class and held-out error per transfer and the
  fingerprint. ``--logs DIR`` keeps the logs there (written once, reused by the next run).

Printed per case (paper, lab): the fastest wall time of ``--repeat`` runs of the whole identify and of its D(s)
selection (``piezo_uio.identification.selection.select_dynamics``), and a SHA-256 of the identified
model (its file without the metadata): a change that only makes identify faster must print the same
fingerprint. Not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
import time

# as the command-line tool sets them (piezo_uio.cli._single_threaded_blas), before numpy is imported
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")

import numpy as np  # noqa: E402


def _paper_chunks():
    from piezo_uio.logs import LogChunk
    from piezo_uio.model.paper import paper_model
    from piezo_uio.runtime.plant import Plant

    m = paper_model()
    Ts = m.sample_time
    rng = np.random.default_rng(0)

    def mk(U, F=None):
        d = Plant(m).simulate(U, F if F is not None else np.zeros_like(U))
        d = d + 0.001 * rng.standard_normal(d.shape)
        return LogChunk(t=np.arange(U.shape[0]) * Ts, U=U, delta=d, F=F, first_row=0)

    ch = {}
    for j, ax in enumerate("yz"):
        U = np.zeros((int(0.1 / Ts), 2))
        U[200:, j] = 5.0
        ch["step_" + ax] = mk(U)
        t = np.arange(int(1.25 / 0.5 / Ts)) * Ts
        U = np.zeros((t.size, 2))
        U[:, j] = 10 * np.sin(2 * np.pi * 0.5 * t)
        ch["sine_" + ax] = mk(U)
        t = np.arange(int(1.0 / Ts)) * Ts
        F = np.zeros((t.size, 2))
        F[:, j] = 10 * np.clip(1.5 * np.sin(np.pi * t), 0, 1)
        ch["push_" + ax] = mk(np.zeros_like(F), F)
    return ch


def _timed(run, repeat: int) -> tuple[float, float, str]:
    """(fastest identify s, its D(s) selection s, fingerprint)."""
    import piezo_uio.identification.identify as ident

    inner = ident.select_dynamics
    spent = []

    def timed_select(*a, **k):
        t0 = time.perf_counter()
        try:
            return inner(*a, **k)
        finally:
            spent.append(time.perf_counter() - t0)

    best, best_sel, digest = float("inf"), float("inf"), ""
    ident.select_dynamics = timed_select
    try:
        for _ in range(repeat):
            spent.clear()
            t0 = time.perf_counter()
            model = run()
            dt = time.perf_counter() - t0
            if dt < best:
                best, best_sel = dt, sum(spent)
            digest = _fingerprint(model)
    finally:
        ident.select_dynamics = inner
    return best, best_sel, digest


def _recommended_logs(folder: str) -> dict:
    """The six calibration logs of the recommended profiles (written into ``folder`` unless there)."""
    from piezo_uio.identification.excitation import DEFAULTS
    from piezo_uio.sim.labsim import LOG_FILES, LOG_NAMES, write_lab_logs

    paths = {k: os.path.join(folder, f"{LOG_FILES[k]}.csv") for k in LOG_NAMES}  # (as write_lab_logs names them)
    if all(os.path.exists(p) for p in paths.values()):
        return paths
    logs = write_lab_logs(folder, seed=0, sine_amplitude=DEFAULTS["amplitude"], sine_frequency=DEFAULTS["frequency"],
                          sine_periods=DEFAULTS["periods"], hold=DEFAULTS["hold"])
    return {k: logs[k] for k in LOG_NAMES}


def _recommended(folder: str, repeat: int) -> None:
    import resource

    import piezo_uio.identification.identify as ident
    from piezo_uio.logs.progress import Stages
    from piezo_uio.sim.labsim import LOG_NAMES

    logs = _recommended_logs(folder)
    inner = ident._fit_transfers
    fits: dict = {}

    def kept(*a, **k):
        out = inner(*a, **k)
        fits.update(out)
        return out

    def cpu() -> float:
        r = [resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
        return sum(x.ru_utime + x.ru_stime for x in r)

    best = None
    ident._fit_transfers = kept
    try:
        for _ in range(repeat):
            fits.clear()
            stages = Stages(quiet=True)
            c0, t0 = cpu(), time.perf_counter()
            model, report = ident.identify_model(*(logs[k] for k in LOG_NAMES), stages=stages)
            stages.start("writing the model")
            with tempfile.TemporaryDirectory(prefix="bench_identify_model_") as tmp:
                model.save(os.path.join(tmp, "model.json"))
            stages.close()
            wall, cpu_s = time.perf_counter() - t0, cpu() - c0
            if best is None or wall < best[0]:
                best = (wall, cpu_s, list(stages.times), dict(fits), report, model)
    finally:
        ident._fit_transfers = inner
    wall, cpu_s, times, fits, report, model = best
    print(f"recommended profiles (lab simulator, seed 0): fastest of {repeat}: wall {wall:.2f} s, "
          f"CPU {cpu_s:.2f} s (this process and its workers; CPU of the fastest run)")
    print("  stage                                        wall [s]   (Gamma fits: in worker processes, overlapping)")
    for name, dt in times:
        print(f"  {name:44s} {dt:8.2f}")
    per: dict = {}
    for pf in fits.values():
        for name, dt in pf.info.get("seconds", {}).items():
            per[name] = per.get(name, 0.0) + dt
    print("  hysteresis candidates, summed over the 4 transfers [s]:")
    for name, dt in per.items():
        print(f"    {name:40s} {dt:8.2f}")
    print("  chosen per transfer: class size, held-out RMS um / mN, max mN:")
    for key, table in report["hysteresis_selection"].items():
        r = next(r for r in table if r.get("chosen"))
        print(f"    {key}  {r['class']:15s} {r['size']:3d}  {r['heldout_rms_um']:.5f} um  {r['heldout_rms_mN']:.5f} mN  "
              f"{r['heldout_max_mN']:.5f} mN")
    print(f"  model fingerprint {_fingerprint(model)}")


def _fingerprint(model) -> str:
    d = {k: v for k, v in model.to_dict().items() if k != "metadata"}  # (file names, dates)
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per case; the fastest is reported (default 3)")
    ap.add_argument("--case", choices=["paper", "lab", "both", "recommended"], default="both", help="default: both")
    ap.add_argument("--logs", metavar="DIR", help="recommended: the logs' folder (written when absent; default: a "
                                                  "temporary folder)")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")
    from piezo_uio.identification.identify import identify_from_chunks, identify_model
    from piezo_uio.sim.labsim import LOG_NAMES, write_lab_logs

    if args.case == "recommended":
        if args.logs:
            _recommended(args.logs, args.repeat)
        else:
            with tempfile.TemporaryDirectory(prefix="bench_identify_") as tmp:
                _recommended(tmp, args.repeat)
        return 0
    cases = ["paper", "lab"] if args.case == "both" else [args.case]
    print(f"{'case':8s} {'identify [s]':>13s} {'D(s) fits [s]':>14s}  model fingerprint")
    with tempfile.TemporaryDirectory(prefix="bench_identify_") as tmp:  # (the lab logs, removed after)
        for case in cases:
            if case == "paper":
                ch = _paper_chunks()

                def run():
                    return identify_from_chunks(ch)[0]
            else:
                logs = write_lab_logs(tmp, seed=0, sine_frequency=2.0, sine_periods=2, hold=0.1)

                def run():
                    return identify_model(*(logs[k] for k in LOG_NAMES))[0]
            best, sel, digest = _timed(run, args.repeat)
            print(f"{case:8s} {best:13.2f} {sel:14.2f}  {digest}")
            sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
