#!/usr/bin/env python3
"""Generate a long synthetic log (CSV or the binary .npy format) for benchmarks and tests.

    python3 tools/make_long_log.py --samples 10000000 --format csv -o long.csv --bench
    python3 tools/make_long_log.py --samples 72000000 --format npy -o long.npy --nan-gap 1.5:0.01

Signals (Ts = --ts, 20 kHz by default): Uy, Uz sums of slow sines (+-8 V); y, z a first-order-lagged,
cross-coupled response to them (um) plus 5 nm RMS noise; with --force, Fy, Fz smooth pushes (mN).
Each --nan-gap START:DURATION (s) replaces y, z by NaN there (invalid samples). Written chunk by chunk
(constant memory) and atomically. --bench then reads the file back with piezo_uio.logs.open_log and
prints the throughput in samples/s (--bench-only reads an existing file without writing it).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

try:
    from piezo_uio import logs
    from piezo_uio.errors import LogError
except ImportError:  # run from a source checkout: tools/ next to python/
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))
    from piezo_uio import logs
    from piezo_uio.errors import LogError


def synth_chunk(start: int, n: int, ts: float, force: bool, gaps: list[tuple[float, float]],
                rng: np.random.Generator) -> logs.LogChunk:
    """Samples start .. start+n-1 of the synthetic log (deterministic in start, except the noise)."""
    t = (start + np.arange(n)) * ts
    w = 2 * np.pi
    uy = 5.0 * np.sin(w * 0.5 * t) + 2.0 * np.sin(w * 7.0 * t + 0.3) + 1.0 * np.sin(w * 0.05 * t)
    uz = 4.0 * np.cos(w * 0.3 * t) + 2.5 * np.sin(w * 11.0 * t + 1.1) + 1.5 * np.sin(w * 0.02 * t)
    # a plausible response: static gains with cross coupling, a small phase lag, and 5 nm RMS noise
    lag = 2e-4
    uy_l = 5.0 * np.sin(w * 0.5 * (t - lag)) + 2.0 * np.sin(w * 7.0 * (t - lag) + 0.3) + np.sin(w * 0.05 * t)
    uz_l = 4.0 * np.cos(w * 0.3 * (t - lag)) + 2.5 * np.sin(w * 11.0 * (t - lag) + 1.1) + 1.5 * np.sin(w * 0.02 * t)
    y = 0.80 * uy_l + 0.05 * uz_l + 0.005 * rng.standard_normal(n)
    z = 0.04 * uy_l + 0.60 * uz_l + 0.005 * rng.standard_normal(n)
    F = None
    if force:
        push = lambda f, ph: 10.0 * np.clip(np.sin(w * f * t + ph), 0.0, None) ** 2  # noqa: E731
        F = np.c_[push(0.2, 0.0), push(0.15, 1.0)]
        y = y - 0.02 * F[:, 0]
        z = z - 0.03 * F[:, 1]
    for g0, glen in gaps:
        sel = (t >= g0) & (t < g0 + glen)
        y[sel] = np.nan
        z[sel] = np.nan
    return logs.LogChunk(t=t, U=np.c_[uy, uz], delta=np.c_[y, z], F=F, first_row=start)


def generate(path: str, samples: int, fmt: str, ts: float, force: bool, gaps: list[tuple[float, float]],
             chunk: int = 1_000_000, seed: int = 1) -> None:
    rng = np.random.default_rng(seed)
    chunks = (synth_chunk(s, min(chunk, samples - s), ts, force, gaps, rng) for s in range(0, samples, chunk))
    if fmt == "npy":
        logs.write_npy(path, chunks)
        return
    names = list(logs.REQUIRED) + (list(logs.OPTIONAL) if force else [])
    with logs.AtomicWriter(path, "wb") as f:
        f.write((f"# synthetic log: {samples} samples, Ts = {ts:g} s\n" + ",".join(names) + "\n").encode())
        for ch in chunks:
            rest = [ch.U, ch.delta] + ([ch.F] if ch.F is not None else [])
            for s in range(0, len(ch), 65536):
                e = s + 65536
                f.write(logs.format_csv_block([ch.t[s:e]] + [a[s:e] for a in rest], [12, 9, 9, 9][: 1 + len(rest)]))


def bench(path: str, chunk_size: int) -> float:
    t0 = time.perf_counter()
    n = 0
    invalid = 0
    with logs.open_log(path, chunk_size=chunk_size) as reader:
        for ch in reader.iter_chunks():
            n += len(ch)
            invalid += int(len(ch) - np.count_nonzero(ch.valid))
    dt = time.perf_counter() - t0
    rate = n / dt
    print(f"read {n} samples ({invalid} invalid) from {path} in {dt:.2f} s: {rate / 1e6:.2f} M samples/s")
    return rate


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=1_000_000, help="number of samples (default 1e6)")
    ap.add_argument("--format", choices=("csv", "npy"), default="csv")
    ap.add_argument("-o", "--output", required=True, help="output file")
    ap.add_argument("--ts", type=float, default=5e-5, help="sample time in s (default 5e-5, 20 kHz)")
    ap.add_argument("--force", action="store_true", help="add Fy, Fz reference force columns")
    ap.add_argument("--nan-gap", action="append", default=[], metavar="START:DURATION",
                    help="make y, z NaN from START for DURATION seconds (repeatable)")
    ap.add_argument("--bench", action="store_true", help="read the file back and print samples/s")
    ap.add_argument("--bench-only", action="store_true", help="only read an existing file (no writing)")
    ap.add_argument("--chunk-size", type=int, default=1_000_000, help="chunk size for --bench")
    args = ap.parse_args(argv)
    gaps = []
    for g in args.nan_gap:
        try:
            a, b = g.split(":")
            gaps.append((float(a), float(b)))
        except ValueError:
            ap.error(f"--nan-gap {g!r}: expected START:DURATION in seconds")
    try:
        if not args.bench_only:
            t0 = time.perf_counter()
            generate(args.output, args.samples, args.format, args.ts, args.force, gaps)
            dt = time.perf_counter() - t0
            print(f"wrote {args.samples} samples to {args.output} in {dt:.2f} s "
                  f"({args.samples / dt / 1e6:.2f} M samples/s)")
        if args.bench or args.bench_only:
            bench(args.output, args.chunk_size)
    except LogError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
