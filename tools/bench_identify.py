#!/usr/bin/env python3
"""Time of ``identify`` and of its D(s) step fits, on two fixed cases, and a fingerprint of the result.

    python tools/bench_identify.py [--repeat 3] [--case paper|lab|both]

* ``paper``: the paper model simulated with 1 nm noise (the step, sine and push logs of
  python_tests/test_identify.py's model-class case), identify with its defaults (D(s) orders 3 and 4
  compared, every estimator).
* ``lab``: the lab simulator's calibration logs (seed 0, the quick protocol: 2 Hz sine of 2 periods,
  0.1 s holds), identify with the defaults.

Printed per case: the fastest wall time of ``--repeat`` runs of the whole identify and of its D(s)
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

import numpy as np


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
            d = {k: v for k, v in model.to_dict().items() if k != "metadata"}  # (file names, dates)
            digest = hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]
    finally:
        ident.select_dynamics = inner
    return best, best_sel, digest


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per case; the fastest is reported (default 3)")
    ap.add_argument("--case", choices=["paper", "lab", "both"], default="both", help="default: both")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the command-line tool sets it
    from piezo_uio.identification.identify import identify_from_chunks, identify_model
    from piezo_uio.sim.labsim import LOG_NAMES, write_lab_logs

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
