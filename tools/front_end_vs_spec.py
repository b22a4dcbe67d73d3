#!/usr/bin/env python3
"""Prints max |C++ front end - docs/hysteresis.md reference| per transfer on the input and models of
python_tests/test_front_end_core.py (1e5 samples: random walk + sine + steps, non-finite samples):
v2_model (yy Preisach 20 cells + 3 creep modes, yz pi, zy api + creep, zz Preisach 24 cells + 2 creep
modes) and everett_model (the same with yy everett 20 cells + linear term, zz everett 24 cells on
non-uniform edges), the figures behind that test's 1e-10 bound.

    python3 tools/front_end_vs_spec.py
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python_tests"))

import numpy as np  # noqa: E402

from test_front_end_core import KEYS, TS, N, core_front_end, everett_model, hard_input, spec_front_end, v2_model  # noqa: E402

U = hard_input(N, 12)
for name, h in (("v2_model", v2_model()), ("everett_model", everett_model())):
    g = core_front_end(h, TS).run(U)
    r = spec_front_end(h, TS, U)
    print(f"{name}:")
    for k, d, span in zip(KEYS, np.abs(g - r).max(axis=0), np.ptp(r, axis=0)):
        print(f"  {k} ({h[k]['kind']}{' + creep' if h[k].get('creep') else ''}): max |C++ - spec| = {d:.3g} um "
              f"(output range {span:.3g} um)")
    print(f"  all: {np.abs(g - r).max():.3g} um over {N} samples (bound in the test: 1e-10)")
