#!/usr/bin/env python3
"""Time and memory of the tool on hostile inputs (the targets of docs/robustness.md), each run as the CLI does it.

    python3 tools/bench_hostile.py [--dir DIR] [--nul-gb 2] [--bomb-gb 1] [--keep] [--models | --models-only]

* a CSV log of 20 000 good rows followed by a NUL tail of --nul-gb GB (a crashed log of a recorder that
  preallocated its file: written as real zero bytes, not a sparse hole, unless --sparse), run through
  ``piezo-uio estimate`` (refused, naming the line): wall time and peak resident memory;
* the same with CR-only line ends (20 MB) and with /dev/zero behind a .csv name;
* a MATLAB v5 log with an extra compressed variable that inflates to --bomb-gb GB from a few MB, read
  by ``read_log`` (the bomb is skipped without inflating it): wall time and peak resident memory.

* model files (``--models``): the 34 MiB version 2 model of a 6000-cell grid, four grids at the cell
  bound (MAX_CELLS, full precision), four PIs at the hysteron bound, and files of JSON_MAX_BYTES whose
  metadata is the costliest JSON to parse (numbers, empty arrays, short strings up to the counts
  allowed), each run through ``design``, ``estimate`` (a 2000-sample log) and ``export-header`` (the
  metadata files as observer files): exit code, wall time and peak resident memory per command.

Peak memory is the child's own VmHWM (Linux /proc/self/status), printed by the child at exit. Files go to --dir (default: a temporary folder next
to the current directory), removed at the end unless --keep. Prints one line per case.
"""

from __future__ import annotations

import argparse
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import time
import zlib

import numpy as np

# the CLI, printing its peak resident memory (VmHWM, Linux) on stderr at exit
_HWM = ("import atexit, sys\n"
        "def _hwm():\n"
        "    try:\n"
        "        sys.stderr.write([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0])\n"
        "    except OSError:\n"
        "        pass\n"
        "atexit.register(_hwm)\n")
CLI = [sys.executable, "-c", _HWM + "from piezo_uio.cli import main; sys.exit(main())"]


def _env() -> dict:
    env = dict(os.environ)
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "python")
    try:
        import piezo_uio  # noqa: F401
    except ImportError:  # run from a source checkout without an installed package
        env["PYTHONPATH"] = os.path.abspath(here) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _run(args, cwd) -> tuple[int, float, int, str]:
    """(exit code, wall seconds, peak RSS kB of the child (its VmHWM; 0 if unknown), its error line)."""
    t0 = time.perf_counter()
    res = subprocess.run(args, cwd=cwd, capture_output=True, env=_env())
    dt = time.perf_counter() - t0
    lines = res.stderr.decode(errors="replace").strip().splitlines()
    peak = 0
    for ln in lines:
        if ln.startswith("VmHWM:"):
            peak = int(ln.split()[1])
    err = [ln for ln in lines if not ln.startswith("VmHWM:")]
    return res.returncode, dt, peak, (err[-1] if err else "")


def _good_rows(n: int) -> bytes:
    t = np.arange(n) * 5e-5
    return b"t,Uy,Uz,y,z\n" + "".join(f"{x:.6f},{np.sin(x):.6f},0.1,0.2,0.3\n" for x in t).encode()


def _mat_element(name: str, n: int, data: bytes | None, nbytes: int | None = None) -> bytes:
    def sub(typ, payload):
        return struct.pack("<II", typ, len(payload)) + payload + b"\0" * (-len(payload) % 8)

    head = sub(6, struct.pack("<II", 6, 0)) + sub(5, struct.pack("<2i", n, 1)) + sub(1, name.encode())
    if data is None:  # the header only: the data tag announces nbytes that the caller streams
        return struct.pack("<II", 14, len(head) + 8 + nbytes) + head + struct.pack("<II", 9, nbytes)
    body = head + sub(9, data)
    return struct.pack("<II", 14, len(body)) + body


def _model_files(d: str) -> dict:
    """{name: (model file or None, observer file or None)}: the hostile model files of ``--models``
    (written into ``d``; an observer file where design cannot make one: refused, or beyond the cap)."""
    import json

    from piezo_uio.limits import JSON_MAX_BYTES, JSON_MAX_CONTAINERS, JSON_MAX_STRINGS, MAX_CELLS, MAX_HYSTERONS
    from piezo_uio.model.loader import load_model

    base = load_model("paper").to_dict()
    base["version"] = 2
    sign = {"yy": 1.0, "yz": -1.0, "zy": -1.0, "zz": 1.0}
    out = {}

    def write(name, text):
        with open(os.path.join(d, name), "w") as f:
            f.write(text)
        return name

    # the case: one 6000-cell grid, weights 0 but one (34 MiB)
    n = 6000
    m = dict(base, hysteresis=dict(base["hysteresis"], yy="@@"))
    grid = (f'{{"kind": "everett", "edges": {json.dumps(np.linspace(-10, 10, n + 1).tolist())}, "weights": [1'
            + ",0" * (n * (n + 1) // 2 - 1) + "]}")
    big = json.dumps(m).replace('"@@"', grid)
    out["6000-cell grid (34 MiB)"] = (write("grid6000.json", big), None)
    subprocess.run(CLI + ["design", "paper", "-o", "paper_obs.json", "-q"], cwd=d, env=_env(), check=True,
                   capture_output=True)
    with open(os.path.join(d, "paper_obs.json")) as f:
        obs = json.dumps(json.load(f), separators=(",", ":"))
    i = obs.index('"model":{')
    j = obs.index(',"gains":')
    out["6000-cell grid (34 MiB) in an observer file"] = (None, write("grid6000_obs.json",
                                                                      obs[:i] + '"model":' + big + obs[j:]))
    del big, grid
    rng = np.random.default_rng(1)
    m = dict(base, hysteresis={})
    n = MAX_CELLS
    for k in sign:
        w = sign[k] * rng.uniform(0, 14.0 / (n * (n + 1) / 2), n * (n + 1) // 2)
        m["hysteresis"][k] = {"kind": "everett", "edges": np.linspace(-10, 10, n + 1).tolist(), "weights": w.tolist(),
                              "linear": 0.1 * sign[k], "creep": {"time_constants": [0.01, 0.1, 1.0, 10.0],
                                                                 "gains": [0.01] * 4}}
    out[f"4 grids of {MAX_CELLS} cells"] = (write("grids.json", json.dumps(m, separators=(",", ":"))), None)
    m = dict(base, hysteresis={})
    for k in sign:
        m["hysteresis"][k] = {"kind": "pi", "thresholds": np.linspace(0, 10, MAX_HYSTERONS).tolist(),
                              "weights": [sign[k] / MAX_HYSTERONS] * MAX_HYSTERONS}
    out[f"4 PIs of {MAX_HYSTERONS} hysterons"] = (write("pis.json", json.dumps(m, separators=(",", ":"))), None)
    # metadata of JSON_MAX_BYTES (as an observer file: the model's design would be beyond the cap)
    i = obs.index('"model":{') + len('"model":{')
    model_text = json.dumps(base, separators=(",", ":"))
    room = JSON_MAX_BYTES - len(obs) - 200
    k_lists = JSON_MAX_CONTAINERS - obs.count("[") - obs.count("{") - 10
    k_strings = JSON_MAX_STRINGS - obs.count('"') // 2 - 10
    for name, body in (("integers", ",".join(["1"] * (room // 2))),
                       ("floats", ",".join(["1.5"] * (room // 4))),
                       ("empty arrays", ",".join(["[]"] * k_lists + ["1.5"] * ((room - 3 * k_lists) // 4))),
                       ("short strings", ",".join(['"ab"'] * k_strings + ["1.5"] * ((room - 5 * k_strings) // 4)))):
        text = obs[:i] + '"notes":[' + body + "]," + obs[i:]
        mtext = model_text[:-1] + ',"notes":[' + body + "]}"
        out[f"{len(text) / (1 << 20):.1f} MiB of {name}"] = (write(f"model_{name[:5]}.json", mtext),
                                                             write(f"meta_{name[:5]}.json", text))
    with open(os.path.join(d, "log.csv"), "wb") as f:
        f.write(_good_rows(2000))
    return out


def bench_models(d: str) -> None:
    """One line per model file and command: exit code, wall time, peak RSS (and the error line)."""
    for name, (model, obs) in _model_files(d).items():
        runs = []
        if model is not None:
            runs.append(("design", CLI + ["design", model, "-o", "o.json", "-q"]))
        target = obs or "o.json"  # (metadata files: design refuses the observer; a prepared one is read)
        runs += [("estimate", CLI + ["estimate", target, "log.csv", "-o", "e.csv", "-q"]),
                 ("export-header", CLI + ["export-header", target, "-o", "e.hpp", "-q"])]
        for cmd, args in runs:
            if cmd != "design" and not os.path.exists(os.path.join(d, target)):
                break  # (design refused: nothing to estimate with)
            rc, dt, peak, err = _run(args, d)
            print(f"{name}: {cmd}: exit {rc} in {dt:.1f} s, peak RSS {peak / 1024:.0f} MB{': ' + err if rc else ''}",
                  flush=True)
        if os.path.exists(os.path.join(d, "o.json")):
            os.remove(os.path.join(d, "o.json"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", help="where to write the files (default: a temporary folder here)")
    ap.add_argument("--nul-gb", type=float, default=2.0, help="size of the NUL tail [GB] (default %(default)s)")
    ap.add_argument("--bomb-gb", type=float, default=1.0, help="inflated size of the .mat bomb [GB] "
                    "(default %(default)s)")
    ap.add_argument("--sparse", action="store_true", help="the NUL tail as a sparse hole (fast to create)")
    ap.add_argument("--keep", action="store_true", help="keep the files")
    ap.add_argument("--models", action="store_true", help="the model files too (design, estimate, export-header)")
    ap.add_argument("--models-only", action="store_true", help="the model files only")
    args = ap.parse_args(argv)
    d = args.dir or tempfile.mkdtemp(prefix="bench_hostile_", dir=".")
    os.makedirs(d, exist_ok=True)
    try:
        if args.models or args.models_only:
            bench_models(d)
            if args.models_only:
                return 0
        # an observer file, once
        rc, dt, _, err = _run(CLI + ["design", "paper", "-o", "obs.json", "-q"], d)
        if rc != 0:
            print(f"design failed: {err}")
            return 1
        # 1. NUL tail
        path = os.path.join(d, "nul.csv")
        good = _good_rows(20_000)
        tail = int(args.nul_gb * 1e9)
        with open(path, "wb") as f:
            f.write(good)
            if args.sparse:
                f.truncate(len(good) + tail)
            else:
                block = b"\0" * (64 << 20)
                left = tail
                while left > 0:
                    f.write(block[:min(left, len(block))])
                    left -= len(block)
        size = os.path.getsize(path)
        rc, dt, peak, err = _run(CLI + ["estimate", "obs.json", "nul.csv", "-o", "e.csv"], d)
        print(f"NUL-tailed CSV, {size / 1e9:.2f} GB{' (sparse)' if args.sparse else ''}: exit {rc} in {dt:.2f} s, "
              f"peak RSS {peak / 1024:.0f} MB: {err}")
        os.remove(path)
        # 2. CR-only line ends
        path = os.path.join(d, "cr.csv")
        with open(path, "wb") as f:
            f.write(b"t,Uy,Uz,y,z\r" + b"0.00005,0.1,0.2,0.3,0.4\r" * 800_000)
        size = os.path.getsize(path)
        rc, dt, peak, err = _run(CLI + ["estimate", "obs.json", "cr.csv", "-o", "e.csv"], d)
        print(f"CR-only CSV, {size / 1e6:.0f} MB: exit {rc} in {dt:.2f} s, peak RSS {peak / 1024:.0f} MB: {err}")
        os.remove(path)
        # 3. /dev/zero
        if os.path.exists("/dev/zero"):
            os.symlink("/dev/zero", os.path.join(d, "zero.csv"))
            rc, dt, peak, err = _run(CLI + ["estimate", "obs.json", "zero.csv", "-o", "e.csv"], d)
            print(f"/dev/zero as zero.csv: exit {rc} in {dt:.2f} s, peak RSS {peak / 1024:.0f} MB: {err}")
        # 4. .mat v5 bomb
        path = os.path.join(d, "bomb.mat")
        n_bomb = int(args.bomb_gb * 1e9) // 8
        zc = zlib.compressobj(1)
        parts = [zc.compress(_mat_element("junk", n_bomb, None, 8 * n_bomb))]
        block = b"\0" * (16 << 20)
        left = 8 * n_bomb
        while left > 0:
            parts.append(zc.compress(block[:min(left, len(block))]))
            left -= len(block)
        parts.append(zc.flush())
        z = b"".join(parts)
        n = 20_000
        t = np.arange(n) * 5e-5
        with open(path, "wb") as f:
            f.write(b"MATLAB 5.0 MAT-file, bench_hostile".ljust(116) + b"\0" * 8 + struct.pack("<H", 0x0100) + b"IM")
            f.write(struct.pack("<II", 15, len(z)) + z)
            for name, col in (("t", t), ("Uy", np.sin(t)), ("Uz", 0 * t), ("y", 0 * t), ("z", 0 * t)):
                zz = zlib.compress(_mat_element(name, n, col.astype("<f8").tobytes()), 1)
                f.write(struct.pack("<II", 15, len(zz)) + zz)
        size = os.path.getsize(path)
        code = _HWM + "from piezo_uio.logs import read_log; print(len(read_log('bomb.mat')))"
        rc, dt, peak, err = _run([sys.executable, "-c", code], d)
        print(f".mat v5, {size / 1e6:.1f} MB with a variable inflating to {8 * n_bomb / 1e9:.2f} GB: exit {rc} in "
              f"{dt:.2f} s, peak RSS {peak / 1024:.0f} MB{': ' + err if rc else ''}")
    finally:
        if not args.keep:
            shutil.rmtree(d, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
