#!/usr/bin/env python3
"""Cost of the general front end (model file version 2, docs/hysteresis.md) against the paper's
classical PI, on the paper model's default "uio" design and the input of tools/bench.py (voltage steps,
pushes, 5 nm noise at 20 kHz):

    python3 tools/bench_front_end.py [--samples N] [--cells N ...] [--kinds preisach everett]

For each front end (the paper's PI; piezo_uio.runtime.front_end.example_front_end: Preisach or everett of N cells
with 2 creep modes on yy and zz, the paper's PIs on the cross transfers):
* instructions per C API step under callgrind (cpp/src/bench.cpp; -O2 portable, and -O3 -march=native
  without AVX-512), as tools/bench.py counts them;
* ns per C API step (median of batches of 1000 steps, -O2 portable, pinned as tools/bench.py);
* batch throughput of piezo_uio.Estimator.run (with_state=False, best of 3) and of the front end
  alone (_core.Hysteresis.run; for the paper PI the same class configured with kind "pi"), M samples/s.
Prints one table. Figures, not tests: nothing here asserts a speed.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy as np  # noqa: E402

import bench  # noqa: E402  (tools/bench.py: input, build, pinning, callgrind)


def _best_rate(fn, n: int, reps: int = 3) -> float:
    best = 0.0
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        best = max(best, n / (time.perf_counter() - t0) / 1e6)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=200_000, help="input length (default 2e5)")
    ap.add_argument("--cells", type=int, nargs="+", default=[20, 32], help="Preisach cells (default 20 32)")
    ap.add_argument("--kinds", nargs="+", default=["preisach", "everett"], choices=["preisach", "everett"],
                    help="cell kinds (default preisach everett)")
    ap.add_argument("--keep", metavar="DIR", help="keep the work files in DIR")
    args = ap.parse_args(argv)

    from piezo_uio.export.header import export_header
    from piezo_uio.runtime.front_end import core_front_end, example_front_end
    from piezo_uio.runtime.plant import Estimator, Plant

    model, obs, U, _ = bench.make_input(args.samples)
    rng = np.random.default_rng(6)
    cases = [("paper PI (15 hysterons)", None)] + [
        (f"{kind} {n} cells + 2 creep modes (yy, zz)", example_front_end(model, cells=n, kind=kind))
        for kind in args.kinds for n in args.cells]
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="piezo_uio_bench_fe-"))
    rows = []
    try:
        prefix, how = bench.pinned_prefix()
        for name, fe in cases:
            work = root / f"case{len(rows)}"
            work.mkdir(parents=True, exist_ok=True)
            delta = Plant(model, front_end=fe).simulate(U) + 0.005 * rng.standard_normal(U.shape)
            export_header(obs, work / "observer_params_double.hpp", scalar="double", front_end=fe)
            log = work / "log.bin"
            np.column_stack([U, delta]).astype("<f8").tofile(log)
            exe = bench.build_bench(work, False)
            ns = bench.run_bench(exe, log, args.samples, prefix)["ns_per_step"]
            ips = bench.callgrind_instructions(exe, log, work)
            try:
                exe_cg = bench.build_bench(work, True, "piezo_uio_bench_native_cg", ["-march=native", "-mno-avx512f"])
                ips_n = bench.callgrind_instructions(exe_cg, log, work)
            except Exception:  # noqa: BLE001 (a compiler without the flag: no figure)
                ips_n = None
            est = Estimator(obs, front_end=fe)
            batch = _best_rate(lambda: (est.reset(), est.run(U, delta, with_state=False)), U.shape[0])
            hyst = fe if fe is not None else model.to_dict()["hysteresis"]
            fe_core = core_front_end(hyst, model.sample_time)
            fe_rate = _best_rate(lambda: (fe_core.reset(), fe_core.run(U)), U.shape[0])
            rows.append((name, type(est._core).__name__, ips, ips_n, ns, batch, fe_rate))
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)

    print(f"input: {args.samples} samples (tools/bench.py make_input); timing: {', '.join(how) or 'unpinned'}")
    head = ("front end", "binding", "insns/step -O2", "insns/step native", "ns/step -O2", "Estimator M/s", "front end M/s")
    print(" | ".join(head))
    for name, cls, ips, ips_n, ns, batch, fe_rate in rows:
        f = lambda v, fmt: fmt.format(v) if v is not None else "n/a"  # noqa: E731
        print(" | ".join([name, cls, f(ips, "{:.0f}"), f(ips_n, "{:.0f}"), f(ns, "{:.1f}"), f"{batch:.1f}", f"{fe_rate:.1f}"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
