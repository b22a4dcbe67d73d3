"""Held-out error of the hysteresis fit on the measured loop in ../shared/data (a real actuator).

``piezo_uio.fit_hysteresis`` on the log up to 3 periods of its 1 Hz sine (the rest before it included),
``.predict(u)`` over the whole log, RMS error on the remaining periods in % of the displacement's
peak-to-peak range. Prints one line per class asked for and the automatic choice.

    python tools/measured_loop.py [--data DIR] [--classes pi,api,everett]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "python"))

FILE = "smarthysteresis_v150_1hz.csv"
FIT_PERIODS = 3.0  #: periods of the sine in the fitted part of the log


def load(folder) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, u, y) of the measured loop: time [s], voltage [V], displacement [um]."""
    d = np.loadtxt(pathlib.Path(folder) / FILE, delimiter=",", usecols=(1, 2, 3))
    return d[:, 0], d[:, 2], d[:, 1]


def split(t, u) -> tuple[int, np.ndarray]:
    """(end of the fitted part, mask of the scored part): 3 periods of the 1 Hz sine after its onset."""
    onset = int(np.flatnonzero(np.abs(u) > 1e-9)[0])
    end = int(np.searchsorted(t, t[onset] + FIT_PERIODS / 1.0))
    scored = np.zeros(t.size, bool)
    scored[end:] = True
    return end, scored


def score(fit, u, y, scored) -> float:
    """Held-out RMS error in % of the peak-to-peak range of y on the scored samples."""
    e = fit.predict(u)[scored] - y[scored]
    return 100.0 * float(np.sqrt(np.mean(e ** 2))) / float(np.ptp(y[scored]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(HERE.parent.parent / "shared" / "data"))
    ap.add_argument("--classes", default="pi,api,everett,auto")
    a = ap.parse_args(argv)
    import piezo_uio

    t, u, y = load(a.data)
    Ts = float(np.median(np.diff(t)))
    end, scored = split(t, u)
    for spec in a.classes.split(","):
        t0 = time.perf_counter()
        fit = piezo_uio.fit_hysteresis(u[:end], y[:end], Ts, classes=None if spec == "auto" else spec)
        print(f"{spec:14s} -> {fit.name:14s} size {fit.size:3d}: held-out {score(fit, u, y, scored):.3f} % of "
              f"peak-to-peak; excursion {fit.excursion:+.1f} V, remanent {fit.remanent:+.3f} um, offset "
              f"{fit.offset:+.3f} um ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
