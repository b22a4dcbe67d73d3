#!/usr/bin/env python3
"""End-to-end log processing benchmark: samples per second of `estimate` from CSV and from the
binary .npy format, and the peak memory of each run.

    python3 tools/bench_logs.py [--samples 2000000] [--repeat 3] [--json]

Each measurement runs in its own process (so that its peak RSS is its own), as `piezo-uio estimate` runs
it (one BLAS thread): read the log in chunks, run the paper observer (default design) in C++, write the
estimate (CSV -> CSV with and without the state columns, npy -> npy), from the first byte read to the
output file renamed into place (interpreter start-up and the design excluded). Each case is run
--repeat times and the fastest run is reported (the others are printed too): on a shared machine, or a
virtual machine whose memory pages are slow the first time they are touched, the later runs are the
machine's steady state. The CPU column is the process's CPU time (all threads: reading, the observer and
the writer overlap in threads). Writing --write-mb (1 GB by default) to the output directory the three ways an output can go
(page cache, write-behind, direct I/O; GB/s to the disk, fsync included, and the whole machine's CPU
seconds per GB) is printed as context: the npy cases write
48 B (without states) or 144 B (with) per sample, CSV about 80 / 227 B; the two '(discarded)' cases
produce the output as usual (formatted, or for npy computed in place, into the direct writer's staging
buffers) but do not write the buffers to the file: the software's own throughput, for when the disk is
the limit.
A run has fixed costs (threads, first use of its buffers: ~0.1 s) that weigh on the
default 2 M samples (0.2-1 s per run); --samples 20000000 shows the rate of a long log.
Targets: >= 2 M samples/s from CSV, >= 10 M samples/s from binary, <= 1 GB.

--warm-gb N first touches (and frees) N GB of memory. On a virtual machine whose host backs guest memory
lazily (--warm-gb 8 once touched 8 GB in 21 s, ~10 us per 4 KB page, and a new
1 GB file was written at 0.3-0.5 GB/s against 3-4 GB/s into pages touched before), the output files' page-cache
pages are then pages the guest has touched already, and the figures show the software and not the
hypervisor. On a physical machine it changes nothing; the default is 0 (measure the machine as it is).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))

CHILD = r"""
import resource, sys, time, json
from piezo_uio.observer.design import design_observer
from piezo_uio.logs import direct_io, estimate_output
from piezo_uio.pipeline.estimate import estimate_log
obs = design_observer("paper")
log, out, states, discard = sys.argv[1], sys.argv[2], sys.argv[3] == "1", sys.argv[4] == "1"
if sys.argv[5] == "1":  # --write-behind: the page-cache writer instead of direct I/O
    direct_io.supported = lambda: False
if discard and sys.argv[5] != "1" and direct_io.supported():
    # the output formatted (or, binary, computed in place) into the staging buffers as usual, but the
    # buffers are not written to the file: the software without the disk
    direct_io.DirectWriter._pwrite = lambda self, mv, offset, n, start=0: None
elif discard:  # no staging writer: the output formatted as usual but written nowhere
    class _Null:
        def write(self, b):
            return memoryview(b).nbytes

        def seek(self, *a):
            return 0

    class _NullAtomic:
        in_place = False  # a file, as far as EstimateWriter is concerned

        def __init__(self, *a, **k):
            pass

        def __enter__(self):
            return _Null()

        def __exit__(self, *exc):
            return False

    estimate_output.AtomicWriter = _NullAtomic
    direct_io.supported = lambda: False  # no file: written straight to _Null
t0, c0 = time.perf_counter(), time.process_time()
res = estimate_log(obs, log, out, quiet=True, states=states)
dt, cpu = time.perf_counter() - t0, time.process_time() - c0
try:  # this process's own peak (ru_maxrss carries the parent's over the fork and exec)
    with open("/proc/self/status") as f:
        peak_kb = int([l for l in f if l.startswith("VmHWM")][0].split()[1])
except (OSError, IndexError, ValueError):
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"samples": res["samples"], "seconds": dt, "cpu_seconds": cpu, "peak_rss_mb": peak_kb / 1024}))
"""


WRITE_BEHIND = False  # --write-behind


def _run(log: str, out: str, states: bool, discard: bool = False) -> dict:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")  # as the command-line tool sets it
    r = subprocess.run([sys.executable, "-c", CHILD, log, out, "1" if states else "0", "1" if discard else "0",
                        "1" if WRITE_BEHIND else "0"],
                       capture_output=True, text=True, env=env)
    if r.returncode != 0:  # (e.g. piezo_uio not installed: `pip install .` first)
        raise SystemExit(f"bench_logs: the estimate run failed (exit {r.returncode}):\n{r.stderr.strip()[-2000:]}")
    if os.path.exists(out):  # each run writes a new file; the last one is not kept (a 20 M-sample CSV is 4.6 GB)
        os.remove(out)
    return json.loads(r.stdout.strip().splitlines()[-1])


def _busy_cpu_seconds() -> float | None:
    """CPU seconds the whole machine has spent busy (all CPUs, kernel threads such as writeback
    included), from /proc/stat; None where there is none."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
    except OSError:
        return None
    user, nice, system, _idle, _iowait, irq, softirq = (int(v) for v in fields[1:8])
    return (user + nice + system + irq + softirq) / os.sysconf("SC_CLK_TCK")


def write_modes(directory: str, total: int = 1 << 30) -> dict[str, tuple[float, float]]:
    """Writing ``total`` bytes (a reused 8 MB block) to a new file in ``directory`` the three ways the
    estimate output can go: through the page cache as it is ("page cache"), with the write-behind
    ("write-behind", the fallback), and with the direct-I/O writer ("direct", the default on Linux).
    Returns {mode: (GB/s, CPU seconds per GB)}: the whole machine's busy CPU time (/proc/stat), so that
    the kernel's writeback threads count too; this process's CPU time where /proc/stat is missing."""
    sys.path.insert(0, os.path.join(HERE, os.pardir, "python"))
    from piezo_uio.logs import direct_io

    block = os.urandom(1 << 20) * 8
    count = max(1, total // len(block))
    total = count * len(block)  # whole blocks
    out = {}
    for mode in ("page cache", "write-behind", "direct"):
        if mode == "direct" and not direct_io.supported():
            continue
        path = os.path.join(directory, "bandwidth.bin")
        b0, r0, t0 = _busy_cpu_seconds(), resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
        with open(path, "wb") as f:
            sink = (direct_io.DirectWriter(f, path) if mode == "direct" else
                    direct_io.WriteBehind(f, path) if mode == "write-behind" else None)
            for _ in range(count):
                f.write(block) if sink is None else sink.write(block)
            if sink is not None:
                sink.finish()
            f.flush()
            os.fsync(f.fileno())  # on the disk, for each mode: the page-cache ones are not done before
        dt, b1, r1 = time.perf_counter() - t0, _busy_cpu_seconds(), resource.getrusage(resource.RUSAGE_SELF)
        os.remove(path)
        if b0 is not None and b1 is not None:
            cpu = b1 - b0
        else:
            cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
        out[mode] = (total / dt / 1e9, cpu / (total / 1e9))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=2_000_000)
    ap.add_argument("--repeat", type=int, default=3, help="runs per case; the fastest is reported")
    ap.add_argument("--warm-gb", type=float, default=0.0,
                    help="touch and free this many GB of memory first (lazily backed VM memory; see above)")
    ap.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    ap.add_argument("--write-mb", type=int, default=1024,
                    help="MB written in each of the three write figures (default 1024)")
    ap.add_argument("--write-behind", action="store_true",
                    help="write the outputs through the page cache with write-behind (the fallback) instead of "
                         "direct I/O, to compare the two")
    args = ap.parse_args()
    global WRITE_BEHIND
    WRITE_BEHIND = args.write_behind
    if args.warm_gb > 0:  # in a process of its own (a child's peak RSS would count this one's at fork)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import sys\nw = bytearray(int(float(sys.argv[1]) * 1e9))\n"
                        "for i in range(0, len(w), 4096):\n    w[i] = 1\n", str(args.warm_gb)], check=True)
        print(f"touched {args.warm_gb:g} GB in {time.perf_counter() - t0:.1f} s")
    if args.samples < 1 or args.repeat < 1 or args.write_mb < 8:
        ap.error("--samples and --repeat must be >= 1, --write-mb >= 8")
    with tempfile.TemporaryDirectory() as d:
        logs = {}
        for fmt in ("csv", "npy"):
            logs[fmt] = os.path.join(d, f"log.{fmt}")
            subprocess.run([sys.executable, os.path.join(HERE, "make_long_log.py"), "--samples", str(args.samples),
                            "--format", fmt, "--force", "-o", logs[fmt]], check=True, capture_output=True)
        modes = write_modes(d, args.write_mb << 20)
        print(f"writing {args.write_mb} MB to the output directory: " + "; ".join(
            f"{m} {gbs:.2f} GB/s, {cpu:.2f} CPU s/GB" for m, (gbs, cpu) in modes.items()))
        cases = [("csv -> csv, with states x1..x12", logs["csv"], os.path.join(d, "o1.csv"), True, False),
                 ("csv -> csv, --no-states", logs["csv"], os.path.join(d, "o2.csv"), False, False),
                 ("npy -> npy, with states", logs["npy"], os.path.join(d, "o3.npy"), True, False),
                 ("npy -> npy, --no-states", logs["npy"], os.path.join(d, "o4.npy"), False, False),
                 ("csv -> (discarded), with states", logs["csv"], os.path.join(d, "o5.csv"), True, True),
                 ("npy -> (discarded), with states", logs["npy"], os.path.join(d, "o6.npy"), True, True)]
        results = {}
        print(f"{'case':36s} {'M samples/s':>12s} {'CPU [s]':>8s} {'peak RSS [MB]':>14s}   "
              f"({args.samples} samples; all runs [M samples/s]; output written "
              f"{'through the page cache, write-behind' if args.write_behind else 'as estimate writes it'})")
        for name, log, out, states, discard in cases:
            # a new output file per run (replacing the previous one would add its deletion to the time)
            runs = [_run(log, f"{out}.{i}{os.path.splitext(out)[1]}", states, discard) for i in range(args.repeat)]
            rates = [r["samples"] / r["seconds"] / 1e6 for r in runs]
            best = runs[max(range(len(runs)), key=lambda i: rates[i])]
            rate = max(rates)
            results[name] = {"msamples_per_s": rate, "all_msamples_per_s": rates, "cpu_seconds": best["cpu_seconds"],
                             "peak_rss_mb": max(r["peak_rss_mb"] for r in runs)}
            print(f"{name:36s} {rate:12.2f} {best['cpu_seconds']:8.2f} {results[name]['peak_rss_mb']:14.0f}   "
                  f"[{', '.join(f'{x:.2f}' for x in rates)}]")
    print("targets: >= 2 M samples/s from CSV, >= 10 M samples/s from binary, peak memory <= 1024 MB "
          "(chunked: independent of the log's length). '(discarded)': produced as for the file, not "
          "written to it: what the software does when writing costs nothing")
    if args.json:
        print(json.dumps({"samples": args.samples, "warm_gb": args.warm_gb, "write_behind": args.write_behind, "write_modes": {m: {"gb_per_s": g, "cpu_s_per_gb": c} for m, (g, c) in modes.items()},
                          "cases": results}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
