#!/usr/bin/env python3
"""The identified default model for the benchmarks: the lab simulator's calibration logs
(piezo_uio.sim.labsim.write_lab_logs, seed 0) through ``identify`` with its defaults, which choose
everett+creep (24 cells on the direct transfers yy, zz, 16 on the cross ones, creep on three modes).

    python3 tools/lab_model.py OUT.json        (minutes on 2 cores: identify's full class search)

Prints the chosen class, cells and creep modes per transfer. tools/bench.py and tools/firmware_check.sh
use it (their --model / MODEL=FILE takes an existing model file instead).
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
try:
    import piezo_uio._core  # noqa: F401
except ImportError:  # a source checkout with _core built in place
    sys.path.insert(0, str(ROOT / "python"))


def describe(model) -> str:
    """'yy everett 24 cells + 3 creep modes, ...' of a model's hysteresis."""
    parts = []
    for key, h in model.hysteresis.items():
        kind = getattr(h, "kind", "pi")
        cells = len(h.edges) - 1 if hasattr(h, "edges") else len(h.weights)
        creep = getattr(h, "creep", None)
        modes = 0 if creep is None else len(creep.time_constants)
        parts.append(f"{key} {kind} {cells}{' cells' if hasattr(h, 'edges') else ' hysterons'}"
                     + (f" + {modes} creep modes" if modes else ""))
    return ", ".join(parts)


def make_lab_model(out: str) -> str:
    from piezo_uio.identification.identify import identify_model
    from piezo_uio.sim.labsim import write_lab_logs

    with tempfile.TemporaryDirectory(prefix="piezo_uio_lab_") as d:
        logs = write_lab_logs(d)
        model, _ = identify_model(logs["step_y"], logs["step_z"], logs["sine_y"], logs["sine_z"],
                                  logs["push_y"], logs["push_z"])
    model.save(out)
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or argv[0].startswith("-"):
        print(__doc__.strip().splitlines()[3].strip(), file=sys.stderr)
        return 2
    from piezo_uio.model.loader import load_model

    out = make_lab_model(os.path.abspath(argv[0]))
    print(f"lab model -> {out}: {describe(load_model(out))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
