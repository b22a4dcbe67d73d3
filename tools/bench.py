#!/usr/bin/env python3
"""Speed of the observer step, all on one input: the paper model's default "uio" design and a log of
voltage steps, pushes and 5 nm noise (1e6 samples at 20 kHz); beside it the identified default model
(everett+creep from the lab simulator's logs, tools/lab_model.py) on the same kind of log.

    python3 tools/bench.py [--json] [--samples N] [--keep DIR] [--model FILE|none]

Measured:
* ns per full step (PI front end + observer update) in C++ double, through the C API (cpp/src/bench.cpp
  built twice here: portable g++ -O2, and -O3 -march=native as the Python extension is built): median
  over batches of 1000 steps, and the worst single step (each step timed alone, minimum over 11 passes
  of the same input, maximum over steps: the step's own worst case without the OS's preemptions) beside
  the 99.99th percentile and the raw maximum of all single timed steps. The benchmark runs pinned to one
  core (sched_setaffinity), with SCHED_FIFO priority 50 when allowed (chrt), its memory locked
  (mlockall) and caches warmed by a first pass;
* batch throughput through the bindings: piezo_uio.Estimator.run(U, delta, with_state=False) on the
  whole input (best of 3), M samples/s; with the state x_hat (run_rows in 65536-sample blocks into reused buffers, as estimate runs it) shown for information;
* the reference loop on the same input: piezo_uio.reference.plant.ReferencePlant.gamma (the PI front end)
  + piezo_uio.reference.observer.ReferenceObserver.run if that module exists, else a plain numpy loop over the runtime form with a numpy PI (on the first 20000 samples), and the
  ratio to the C++ step;
* the C API's step is the sparse one (SparseFlashObserver, over the exported nonzeros of the stacked
  matrix); --dense builds the dense FlashObserver instead (-DPIEZO_UIO_DENSE_STEP), for comparison;
* instructions per step under callgrind (the benchmark's step loop only, --toggle-collect).

* the identified model's C API step: median and worst ns per step (-O2 portable, -O3 -march=native) and
  instructions per step (keys identified_*).

Prints a table; with --json, one JSON object as the last line (keys ns_per_step, worst_ns_per_step,
batch_msamples_per_s, reference_us_per_step, speedup_vs_reference, instructions_per_step: the portable
-O2 build; the same with the suffix _native for -O3 -march=native; p9999_ns_per_step[_native]).
Targets: <= 150 ns per step, worst <= 500 ns, >= 10 M samples/s, >= 1000x the reference.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
try:
    import piezo_uio._core  # noqa: F401
except ImportError:  # a source checkout with _core built in place
    sys.path.insert(0, str(ROOT / "python"))

import numpy as np  # noqa: E402

DENSE = False  #: --dense: the dense step
TARGETS = {"ns_per_step": 150.0, "worst_ns_per_step": 500.0, "batch_msamples_per_s": 10.0,
           "speedup_vs_reference": 1000.0}


def make_input(samples: int, seed: int = 6, model_spec: str = "paper"):
    from piezo_uio.model.loader import load_model
    from piezo_uio.observer.design import design_observer
    from piezo_uio.runtime.plant import Plant
    from piezo_uio.sim import scenarios

    model = load_model(model_spec)
    obs = design_observer(model, method="uio" if model_spec == "paper" else "auto")
    t = np.arange(samples) * model.sample_time
    U = np.zeros((samples, 2))
    for i, ts in enumerate(np.arange(0.2, t[-1], 0.5)):
        U[t >= ts, 0] = 5.0 * (1.0, -1.0, 0.0, 0.5, -0.5)[i % 5]
        U[t >= ts + 0.13, 1] = 5.0 * (-1.0, 1.0, 0.5, 0.0, -0.5)[i % 5]
    F = np.zeros((samples, 2))
    period = 4.0
    for start in np.arange(1.0, t[-1], period):
        F[:, 0] += scenarios._smooth_push(t, start, 0.3, 0.6, 10.0)
        F[:, 1] += scenarios._smooth_push(t, start + 2.0, 0.3, 0.6, 10.0)
    delta = Plant(model).simulate(U, F) + 0.005 * np.random.default_rng(seed).standard_normal((samples, 2))
    return model, obs, U, delta


def numpy_reference_loop(obs, model, U, delta):
    """Per-sample numpy loop: PI (4 x nh play operators) then the runtime form."""
    from piezo_uio.model.model import TRANSFERS

    nh = max(len(model.hysteresis[k].weights) for k in TRANSFERS)
    R = np.zeros((4, nh))
    W = np.zeros((4, nh))
    for t, k in enumerate(TRANSFERS):
        r = np.asarray(model.hysteresis[k].thresholds, float)
        w = np.asarray(model.hysteresis[k].weights, float)
        R[t, : r.size], R[t, r.size:] = r, r[-1]
        W[t, : w.size] = w
    S = np.zeros((4, nh))
    Ao, Bo, Co, Do = obs.Ao, obs.Bo, obs.Co[:4], obs.Do[:4]
    w = np.zeros(obs.nw)
    u = np.zeros(6)
    F = np.empty((U.shape[0], 2))
    idx = np.array([0, 1, 0, 1])
    for k in range(U.shape[0]):
        uk = U[k, idx][:, None]
        S = np.maximum(uk - R, np.minimum(uk + R, S))
        u[2:] = np.sum(W * S, axis=1)
        u[:2] = delta[k]
        out = Co @ w + Do @ u
        w = Ao @ w + Bo @ u
        F[k] = out[:2]
    return F


def reference_us_per_step(obs, model, U, delta, n=20000):
    n = min(n, U.shape[0])
    try:
        from piezo_uio.reference.observer import ReferenceObserver  # optional module
    except ImportError:
        ReferenceObserver = None
    if ReferenceObserver is not None:
        from piezo_uio.reference.plant import ReferencePlant

        ref = ReferenceObserver(obs)
        t0 = time.perf_counter()
        g = ReferencePlant(model).gamma(U[:n])  # the reference PI front end
        ref.run(delta[:n], g)
        return (time.perf_counter() - t0) / n * 1e6, "ReferencePlant.gamma + ReferenceObserver.run"
    t0 = time.perf_counter()
    numpy_reference_loop(obs, model, U[:n], delta[:n])
    return (time.perf_counter() - t0) / n * 1e6, "numpy loop (PI + runtime form)"


def build_bench(work: Path, native: bool, name: str = "piezo_uio_bench", extra=()) -> Path:
    cxx = os.environ.get("CXX", "g++")
    if shutil.which(cxx) is None:
        raise SystemExit(f"bench: C++ compiler {cxx!r} not found")
    eigen = os.environ.get("EIGEN_INC", "/usr/include/eigen3")
    if not Path(eigen, "Eigen", "Core").exists():
        try:
            import cmeel  # noqa: F401

            cands = glob.glob(str(Path(sys.prefix) / "lib" / "python*" / "site-packages" / "cmeel.prefix" / "include" / "eigen3"))
            eigen = cands[0] if cands else eigen
        except ImportError:
            pass
    exe = work / name
    if DENSE:
        extra = (*extra, "-DPIEZO_UIO_DENSE_STEP")
    cmd = [cxx, "-std=c++17", "-O3" if native else "-O2", *extra, "-DNDEBUG", "-DPIEZO_UIO_DOUBLE",
           '-DPIEZO_UIO_PARAMS_HEADER="observer_params_double.hpp"', f"-I{ROOT / 'cpp' / 'include'}",
           f"-I{eigen}", f"-I{work}", f"-I{ROOT / 'cpp' / 'src'}",
           str(ROOT / "cpp" / "src" / "piezo_uio_c.cpp"), str(ROOT / "cpp" / "src" / "bench.cpp"), "-o", str(exe)]
    if native:
        cmd.insert(2, "-march=native")
    subprocess.run(cmd, check=True)
    return exe


def identified_figures(model_file, samples: int, work: Path, prefix) -> dict:
    """The C API step of the identified default model (everett+creep, tools/lab_model.py) on the same
    kind of log: median ns per step (-O2 portable, -O3 -march=native), worst single step, instructions
    per step, and the table rows."""
    from piezo_uio.export.header import export_header

    sys.path.insert(0, str(ROOT / "tools"))
    from lab_model import describe, make_lab_model

    if model_file is None:
        model_file = ROOT / "build" / "lab-model" / "model.json"
        if not model_file.exists():
            print(f"bench: identify on the lab simulator's logs -> {model_file} (minutes)", file=sys.stderr)
            model_file.parent.mkdir(parents=True, exist_ok=True)
            make_lab_model(str(model_file))
    model, obs, U, delta = make_input(samples, model_spec=str(model_file))
    work.mkdir(parents=True, exist_ok=True)
    export_header(obs, work / "observer_params_double.hpp", scalar="double")
    log = work / "log.bin"
    np.column_stack([U, delta]).astype("<f8").tofile(log)
    r = run_bench(build_bench(work, False), log, samples, prefix)
    rn = run_bench(build_bench(work, True, "piezo_uio_bench_native", ["-march=native"]), log, samples, prefix)
    ips = callgrind_instructions(work / "piezo_uio_bench", log, work)
    what = describe(model)
    rows = [(f"identified model ({obs.method}, nw = {obs.nw})", what, ""),
            ("  C++ step, median of batches (double, -O2 / -O3 -march=native)",
             f"{r['ns_per_step']:.1f} / {rn['ns_per_step']:.1f} ns", "<= 150 ns (-O2)"),
            ("  C++ step, worst single step (-O2 / native)",
             f"{r['worst_ns_per_step']:.0f} / {rn['worst_ns_per_step']:.0f} ns", ""),
            ("  instructions per step (callgrind, -O2)", f"{ips:.0f}" if ips else "n/a (no valgrind)", "")]
    return {"ns_per_step": round(r["ns_per_step"], 2), "ns_per_step_native": round(rn["ns_per_step"], 2),
            "worst_ns_per_step": round(r["worst_ns_per_step"], 1),
            "instructions_per_step": round(ips, 1) if ips else None, "model": what, "rows": rows}


def pinned_prefix():
    """Command prefix for the timed run: one core (the last one allowed), SCHED_FIFO 50 if permitted."""
    how = []
    prefix = []
    try:
        cpu = max(os.sched_getaffinity(0))
        if shutil.which("taskset"):
            prefix += ["taskset", "-c", str(cpu)]
            how.append(f"pinned to cpu {cpu}")
    except (AttributeError, OSError):
        pass
    if shutil.which("chrt"):
        probe = subprocess.run(["chrt", "-f", "50", "true"], capture_output=True)
        if probe.returncode == 0:
            prefix = ["chrt", "-f", "50"] + prefix
            how.append("SCHED_FIFO 50")
    return prefix, how


def run_bench(exe: Path, log: Path, samples: int, prefix) -> dict:
    r = parse_kv(subprocess.run([*prefix, str(exe), str(log), str(samples), "1000"], check=True,
                                capture_output=True, text=True).stdout)
    return {k: (float(v) if re.fullmatch(r"[-+0-9.eE]+", v) else v) for k, v in r.items()}


def parse_kv(text: str) -> dict:
    return dict(line.split("=", 1) for line in text.splitlines() if "=" in line)


def callgrind_instructions(exe: Path, log: Path, work: Path, steps: int = 20000):
    if shutil.which("valgrind") is None:
        return None
    out = work / "callgrind.out"
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                    "--toggle-collect=piezo_uio_bench_loop", str(exe), str(log), str(steps), str(steps),
                    "--count-only"], check=True, capture_output=True)
    m = re.search(r"^(?:summary|totals):\s+(\d+)", out.read_text(), re.M)
    return int(m.group(1)) / steps if m else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    ap.add_argument("--samples", type=int, default=1_000_000, help="input length (default 1e6)")
    ap.add_argument("--native", action="store_true", help="(kept for compatibility: both builds are always run)")
    ap.add_argument("--dense", action="store_true", help="benchmark the dense step (-DPIEZO_UIO_DENSE_STEP)")
    ap.add_argument("--keep", metavar="DIR", help="keep the work files in DIR")
    ap.add_argument("--model", metavar="FILE",
                    help="the identified model timed beside the paper's (default: build/lab-model/model.json, "
                         "made by tools/lab_model.py when missing; 'none' skips it)")
    args = ap.parse_args(argv)
    global DENSE
    DENSE = args.dense

    from piezo_uio.export.header import export_header
    from piezo_uio.runtime.plant import Estimator

    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="piezo_uio_bench-"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        model, obs, U, delta = make_input(args.samples)
        export_header(obs, work / "observer_params_double.hpp", scalar="double")
        log = work / "log.bin"
        np.column_stack([U, delta]).astype("<f8").tofile(log)

        exe = build_bench(work, False)
        exe_nat = build_bench(work, True, "piezo_uio_bench_native", ["-march=native"])
        prefix, how = pinned_prefix()
        r = run_bench(exe, log, args.samples, prefix)
        rn = run_bench(exe_nat, log, args.samples, prefix)
        if r.get("mlocked") == 1.0:
            how.append("mlockall")
        how.append("warm-up pass")
        ns, worst, raw_worst = r["ns_per_step"], r["worst_ns_per_step"], r["raw_worst_ns"]
        ns_n, worst_n = rn["ns_per_step"], rn["worst_ns_per_step"]

        est = Estimator(obs)
        rates, rates_state = [], []
        for _ in range(3):
            est.reset()
            t0 = time.perf_counter()
            est.run(U, delta, with_state=False)
            rates.append(U.shape[0] / (time.perf_counter() - t0) / 1e6)
        # with x_hat: as estimate runs it (run_rows in 65536-sample blocks into reused buffers), so that
        # the figure is the computation and not the page faults of a fresh (N, 12) output
        t = np.arange(U.shape[0]) * obs.Ts
        rows_buf = np.empty((65536, 6 + obs.nx))
        status_buf = np.empty(65536, np.uint8)
        for _ in range(3):
            est.reset()
            t0 = time.perf_counter()
            for s in range(0, U.shape[0], 65536):
                est.run_rows(t[s:s + 65536], U[s:s + 65536], delta[s:s + 65536], with_state=True, out=rows_buf,
                             status=status_buf)
            rates_state.append(U.shape[0] / (time.perf_counter() - t0) / 1e6)
        batch = max(rates)

        ident = None
        if args.model != "none":
            ident = identified_figures(args.model, args.samples, work / "identified", prefix)
        ref_us, ref_name = reference_us_per_step(obs, model, U, delta)
        speedup = ref_us * 1e3 / ns
        speedup_n = ref_us * 1e3 / ns_n
        ips = callgrind_instructions(exe, log, work)
        # valgrind does not run AVX-512: the native count is for -march=native without AVX-512
        try:
            exe_cg = build_bench(work, True, "piezo_uio_bench_native_cg", ["-march=native", "-mno-avx512f"])
            ips_n = callgrind_instructions(exe_cg, log, work)
        except subprocess.CalledProcessError:
            ips_n = None
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)

    nw = obs.nw
    S = np.block([[obs.Ao, obs.Bo], [obs.Co[:4], obs.Do[:4]]])
    macs = S.size  # the stacked [Ao Bo; Cf Df] [w; u] product (dense)
    nnz = int(np.count_nonzero(S))  # what the C API's sparse step does (SparseFlashObserver)
    pi_ops = 4 * max(len(model.hysteresis[k].weights) for k in model.hysteresis)
    res = {"ns_per_step": round(ns, 2), "worst_ns_per_step": round(worst, 1),
           "batch_msamples_per_s": round(batch, 2), "reference_us_per_step": round(ref_us, 2),
           "speedup_vs_reference": round(speedup, 0),
           "instructions_per_step": round(ips, 1) if ips is not None else None,
           "p9999_ns_per_step": round(r["p9999_ns_per_step"], 1),
           "ns_per_step_native": round(ns_n, 2), "worst_ns_per_step_native": round(worst_n, 1),
           "p9999_ns_per_step_native": round(rn["p9999_ns_per_step"], 1),
           "speedup_vs_reference_native": round(speedup_n, 0),
           "instructions_per_step_native": round(ips_n, 1) if ips_n is not None else None,
           "nonzeros": nnz, "worst_case_method": ", ".join(how)}
    rows = [
        ("C++ step, median of batches (double, -O2 portable)", f"{ns:.1f} ns", "<= 150 ns"),
        ("C++ step, median of batches (double, -O3 -march=native)", f"{ns_n:.1f} ns", ""),
        ("C++ step, worst single step (-O2 / native)",
         f"{worst:.0f} / {worst_n:.0f} ns (min over {int(r['passes'])} passes, max over steps)", "<= 500 ns"),
        ("C++ step, 99.99th percentile of all timed steps (-O2 / native)",
         f"{r['p9999_ns_per_step']:.0f} / {rn['p9999_ns_per_step']:.0f} ns (raw max {raw_worst / 1e3:.0f} us)", ""),
        ("worst-case conditions", ", ".join(how), ""),
        ("batch via bindings, with_state=False", f"{batch:.1f} M samples/s", ">= 10"),
        ("batch via bindings, with x_hat (run_rows, reused buffers)", f"{max(rates_state):.1f} M samples/s", "(info)"),
        (f"reference loop: {ref_name}", f"{ref_us:.1f} us/step", ""),
        ("speedup C++ step vs reference (-O2 / native)", f"{speedup:.0f} / {speedup_n:.0f} x", ">= 1000 x"),
        ("instructions per step (callgrind, -O2 / native without AVX-512)",
         (f"{ips:.0f} / " + (f"{ips_n:.0f}" if ips_n else "n/a")) if ips else "n/a (no valgrind)", ""),
        ("arithmetic of one step", f"{nnz} multiply-adds over the nonzeros of the {macs}-entry product (nw = {nw}) + {pi_ops} play ops "
                                   f"(2 compares + 1 multiply-add each)", ""),
    ]
    if ident is not None:
        res.update({f"identified_{k}": v for k, v in ident.items() if k != "rows"})
        rows += ident["rows"]
    w0 = max(len(a) for a, _, _ in rows)
    w1 = max(len(b) for _, b, _ in rows)
    print(f"{'measure':<{w0}}  {'value':<{w1}}  target")
    for a, b, c in rows:
        print(f"{a:<{w0}}  {b:<{w1}}  {c}")
    def met(n, wst, sp):
        return (n <= TARGETS["ns_per_step"] and wst <= TARGETS["worst_ns_per_step"]
                and batch >= TARGETS["batch_msamples_per_s"] and sp >= TARGETS["speedup_vs_reference"])

    print("targets: -O2 portable " + ("all met" if met(ns, worst, speedup) else "MISSED")
          + ", -O3 -march=native " + ("all met" if met(ns_n, worst_n, speedup_n) else "MISSED")
          + ("" if ident is None else ", identified model -O2 "
             + ("met" if ident["ns_per_step"] <= TARGETS["ns_per_step"] else "MISSED")) + " (see the table)")
    if args.json:
        print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
