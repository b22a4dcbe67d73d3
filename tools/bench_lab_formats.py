#!/usr/bin/env python3
"""Estimate a long lab log recorded as MDF4 or HDF5 against the same log as .npy: time and peak memory.

    python3 tools/bench_lab_formats.py --minutes 60            # the 1-hour 20 kHz log (72 M samples)
    python3 tools/bench_lab_formats.py --minutes 5 --formats npy,mf4,h5,mdf   # MDF3 too
    python3 tools/bench_lab_formats.py --minutes 60 --repeat 3   # on a shared machine: best of 3, in turn

The log (tools/make_long_log.py's synthetic signals, t, Uy, Uz, y, z) is written once per format by its
own library: numpy (.npy), h5py (.h5: one chunked dataset per signal in a group, with unit attributes)
and asammdf (.mf4: one channel group, ControlDesk-style path names, units; .mdf: the same as MDF 3.30),
chunk by chunk. Each is then
estimated by `estimate_log` in a fresh process (the output formatted as .npy rows but written nowhere:
tools/bench_logs.py's "discard" mode, so the figures are the reading and the estimation); printed: wall
seconds, CPU seconds, peak resident memory, and each format's time relative to .npy. The files are
removed at the end unless --keep.

On a shared machine the wall time follows the other processes' load: ``--repeat N`` writes every format
first and then estimates them in turn N times (npy, h5, mf4, npy, ...), each format's best run (least
wall time) printed at the end with its ratios to the best .npy run, wall and CPU.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "python"))

import numpy as np  # noqa: E402

from bench_logs import _run  # noqa: E402
from make_long_log import synth_chunk  # noqa: E402
from piezo_uio import logs  # noqa: E402

NAMES = ("Uy", "Uz", "y", "z")
UNITS = {"Uy": "V", "Uz": "V", "y": "um", "z": "um"}


def _chunks(samples: int, ts: float, chunk: int = 1_000_000):
    rng = np.random.default_rng(1)
    for s in range(0, samples, chunk):
        yield synth_chunk(s, min(chunk, samples - s), ts, False, [], rng)


def _cols(ch) -> dict:
    return {"t": ch.t, "Uy": ch.U[:, 0], "Uz": ch.U[:, 1], "y": ch.delta[:, 0], "z": ch.delta[:, 1]}


def write_h5(path: str, samples: int, ts: float) -> None:
    import h5py

    with h5py.File(path, "w") as f:
        g = f.create_group("rig")
        ds = {c: (f if c == "t" else g).create_dataset(c, shape=(samples,), dtype="<f8", chunks=(1 << 16,))
              for c in ("t",) + NAMES}
        for c, u in UNITS.items():
            ds[c].attrs["unit"] = u
        ds["t"].attrs["unit"] = "s"
        for ch in _chunks(samples, ts):
            cols = _cols(ch)
            a = ch.first_row
            for c, d in ds.items():
                d[a:a + len(ch)] = cols[c]


def write_mf4(path: str, samples: int, ts: float, version: str = "4.10") -> None:
    import asammdf

    mdf = asammdf.MDF(version=version)
    first = True
    for ch in _chunks(samples, ts):
        cols = _cols(ch)
        if first:
            mdf.append([asammdf.Signal(cols[c], ch.t, name=f"Model Root/Plant IO/{c}", unit=UNITS[c]) for c in NAMES],
                       acq_name="20 kHz")
            first = False
        else:
            mdf.extend(0, [(ch.t, None)] + [(cols[c], None) for c in NAMES])
    mdf.save(path, overwrite=True)
    mdf.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=60.0, help="log length (default %(default)s)")
    ap.add_argument("--rate", type=float, default=20_000.0, help="sample rate [Hz] (default %(default)s)")
    ap.add_argument("--formats", default="npy,h5,mf4", help="comma-separated, npy first (default %(default)s)")
    ap.add_argument("--dir", default=None, help="where the logs are written (default: a temporary folder)")
    ap.add_argument("--keep", action="store_true", help="keep the logs")
    ap.add_argument("--repeat", type=int, default=1, help="estimate every format this many times, in turn, "
                    "and report the best run of each (default %(default)s)")
    args = ap.parse_args()
    samples = int(round(args.minutes * 60 * args.rate))
    ts = 1.0 / args.rate
    formats = [f.strip() for f in args.formats.split(",") if f.strip()]
    d = args.dir or tempfile.mkdtemp(prefix="bench_lab_")
    os.makedirs(d, exist_ok=True)
    writers = {"npy": lambda p: logs.write_npy(p, _chunks(samples, ts)), "h5": lambda p: write_h5(p, samples, ts),
               "mf4": lambda p: write_mf4(p, samples, ts), "mdf": lambda p: write_mf4(p, samples, ts, "3.30")}
    print(f"{samples} samples ({args.minutes:g} min at {args.rate:g} Hz), t, Uy, Uz, y, z; estimate_log, paper "
          "observer, states written, output discarded")
    paths = {fmt: os.path.join(d, f"long.{fmt}") for fmt in formats}
    best: dict[str, dict] = {}
    try:
        if args.repeat > 1:
            for fmt in formats:
                t0 = time.perf_counter()
                writers[fmt](paths[fmt])
                print(f"{fmt:4s} {os.path.getsize(paths[fmt]) / 1e9:6.2f} GB written in {time.perf_counter() - t0:6.1f} s",
                      flush=True)
        for rep in range(args.repeat):
            for fmt in formats:
                path = paths[fmt]
                wrote = None
                if args.repeat == 1:
                    t0 = time.perf_counter()
                    writers[fmt](path)
                    wrote = time.perf_counter() - t0
                r = _run(path, os.path.join(d, "out.npy"), True, discard=True)
                if fmt not in best or r["seconds"] < best[fmt]["seconds"]:
                    best[fmt] = r
                base = best.get("npy")
                rel = f", {r['seconds'] / base['seconds']:.2f}x the .npy time" if base and fmt != "npy" else ""
                size = f"{os.path.getsize(path) / 1e9:6.2f} GB" + (f" (written in {wrote:6.1f} s)" if wrote else "")
                print(f"{fmt:4s} {size}: estimate {r['seconds']:7.1f} s wall, {r['cpu_seconds']:7.1f} s CPU, "
                      f"peak RSS {r['peak_rss_mb']:7.0f} MB{rel}" + (f" (run {rep + 1})" if args.repeat > 1 else ""),
                      flush=True)
                if not args.keep and args.repeat == 1:
                    os.remove(path)
        if args.repeat > 1 and "npy" in best:
            b = best["npy"]
            print(f"best of {args.repeat} runs each:")
            for fmt, r in best.items():
                print(f"{fmt:4s} {r['seconds']:7.1f} s wall ({r['seconds'] / b['seconds']:.2f}x .npy), "
                      f"{r['cpu_seconds']:7.1f} s CPU ({r['cpu_seconds'] / b['cpu_seconds']:.2f}x), "
                      f"peak RSS {r['peak_rss_mb']:5.0f} MB", flush=True)
    finally:
        if not args.keep:
            for path in paths.values():
                if os.path.exists(path):
                    os.remove(path)
        if not args.keep and args.dir is None:
            shutil.rmtree(d, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
