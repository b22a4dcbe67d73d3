"""Force estimation on the lab-like plant's validation logs, demagnetised and remanent starts.

Runs ``piezo_uio.sim.labsim.end_to_end`` (calibration by the recommended profiles, identify, the
default observer) and prints its estimation table: every validation log with the initial state found
from its first samples at rest (the default), and the remanent-start logs also from the demagnetised
state ("(from 0)"). ``--quick`` restricts identify to the classes pi, api+creep and D(s) order 3 with
short quasi-static logs (minutes less; the test suite's quick end to end); the default is the full
class search on 0.5 Hz / 4-period quasi-static logs (the suite's --full run); ``--recommended``
calibrates with the profiles ``piezo-uio excitation`` writes by default (0.1 Hz decaying sine of 5
periods after 1.5 s holds).

    python tools/bench_remanent.py [--quick | --recommended] [--seed 0] [--start estimate|demagnetised]
"""

from __future__ import annotations

import argparse
import functools
import pathlib
import sys
import tempfile

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "python"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true")
    mode.add_argument("--recommended", action="store_true", help="the default excitation profiles")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--start", default="estimate", choices=["estimate", "demagnetised"])
    a = ap.parse_args(argv)
    import piezo_uio.identification.identify as ident
    from piezo_uio.sim import labsim

    if a.recommended:
        from piezo_uio.identification.excitation import DEFAULTS

        signals = {"sine_amplitude": DEFAULTS["amplitude"], "sine_frequency": DEFAULTS["frequency"],
                   "sine_periods": DEFAULTS["periods"], "hold": DEFAULTS["hold"]}
    elif a.quick:
        ident.identify_model = functools.partial(ident.identify_model, hysteresis="pi,api+creep", order=3)
        signals = {"sine_frequency": 2.0, "sine_periods": 2, "hold": 0.1}
    else:
        signals = {"sine_frequency": 0.5, "sine_periods": 4, "hold": 0.5}
    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        labsim.end_to_end(tmp, echo=lines.append, seed=a.seed, initial_state=a.start, **signals)
    start = next(i for i, ln in enumerate(lines) if ln.startswith("estimation on the validation logs"))
    print("\n".join(lines[start:]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
