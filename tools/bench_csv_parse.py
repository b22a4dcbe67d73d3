#!/usr/bin/env python3
"""Speed of the compiled CSV block parser and of read_log on a CSV log, with and without that parser.

    python3 tools/make_long_log.py --samples 2000000 --format csv --force -o log.csv
    python3 tools/bench_csv_parse.py log.csv [--reps 15]

Prints ns/row of ``_core.parse_csv_block`` over all data lines of the file as one block (the file read
into memory first; threads=1 and threads=2, interleaved, best of --reps: the speed of a shared machine
drifts), then the seconds of ``piezo_uio.logs.read_log`` (best of --reps // 3 runs) with the compiled parser
and with it disabled (pyarrow then parses the blocks).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

try:
    from piezo_uio import _core
    from piezo_uio.logs import csv_reader, read_log
except ImportError:  # run from a source checkout: tools/ next to python/
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))
    from piezo_uio import _core
    from piezo_uio.logs import csv_reader, read_log


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("log", help="a CSV log (comment lines, one header row, then data rows)")
    ap.add_argument("--reps", type=int, default=15)
    args = ap.parse_args(argv)
    ba = bytearray(Path(args.log).read_bytes())
    src = csv_reader.CsvSource(args.log, {}, 1 << 16)  # for the header: delimiter, fields, columns
    src.f.close()
    lo = src.header_end
    best = {1: float("inf"), 2: float("inf")}
    n = 0
    for _ in range(args.reps):
        for threads in (1, 2):
            t0 = time.perf_counter()
            a = _core.parse_csv_block(ba, lo, len(ba), src.col_fields, src.n_fields, src.delimiter, threads)
            best[threads] = min(best[threads], time.perf_counter() - t0)
            if a is None:
                print("the compiled parser refuses this file (not in the simple form)", file=sys.stderr)
                return 1
            n = a.shape[0]
            del a
    wanted = sum(c >= 0 for c in src.col_fields)
    for threads, dt in best.items():
        print(f"parse_csv_block, {n} rows of {wanted} numbers, threads={threads}: {dt * 1e9 / n:.1f} ns/row "
              f"(best of {args.reps})")
    real = csv_reader._compiled_csv_parser
    runs = max(1, args.reps // 3)
    for label, parser in (("with the compiled parser", real), ("without it (pyarrow)", lambda: None)):
        csv_reader._compiled_csv_parser = parser
        dt = float("inf")
        for _ in range(runs):
            t0 = time.perf_counter()
            ch = read_log(args.log)
            dt = min(dt, time.perf_counter() - t0)
        print(f"read_log {label}: {dt:.3f} s = {len(ch) / dt / 1e6:.2f} M rows/s (best of {runs})")
    csv_reader._compiled_csv_parser = real
    return 0


if __name__ == "__main__":
    sys.exit(main())
