"""The summary of an estimated log, shared by the causal estimate (:mod:`piezo_uio.pipeline.estimate`) and
the smoother (:mod:`piezo_uio.pipeline.smooth`): the error figures against reference forces, the voltage
range against the model's calibrated one, the invalid-sample count, the decimated series of ``--plot``,
the ``--summary`` JSON and the console line."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from piezo_uio.errors import PiezoUIOError
from piezo_uio.files.jsonfile import save_json
from piezo_uio.limits import INPUT_LIMIT
from piezo_uio.pipeline.outputs import log_name

__all__ = ["PLOT_POINTS", "ErrorAccumulator", "VoltageRange", "PlotBuffer", "LogTally", "write_summary",
           "summary_line"]

PLOT_POINTS = 20_000  #: at most about this many points per curve in --plot (every k-th sample beyond)


@dataclass
class ErrorAccumulator:
    """Running per-axis max |error| and RMS error of F_hat against F over valid samples."""

    n: np.ndarray = field(default_factory=lambda: np.zeros(2))
    sq: np.ndarray = field(default_factory=lambda: np.zeros(2))
    max: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def add(self, F: np.ndarray, F_hat: np.ndarray, valid: np.ndarray) -> None:
        """Add the samples of one chunk: F, F_hat (n, 2) (any strides), valid (n,) bool or 0/1."""
        from piezo_uio import _core

        n, sq, mx = _core.error_sums(F, F_hat, valid)
        self.n += n
        self.sq += sq
        self.max = np.maximum(self.max, mx)

    def absorb(self, sums: np.ndarray) -> None:
        """Add sums accumulated elsewhere (``Estimator.run_rows(..., F=, errors=sums)``): the (6,) array
        [count y, count z, sum of squares y, z, max |error| y, z]."""
        self.n += sums[0:2]
        self.sq += sums[2:4]
        self.max = np.maximum(self.max, sums[4:6])

    def result(self) -> dict:
        out = {}
        for i, ax in enumerate(("Fy", "Fz")):
            if self.n[i] > 0:
                out[ax] = {"max_error_mN": float(self.max[i]), "rms_error_mN": float(math.sqrt(self.sq[i] / self.n[i])),
                           "samples": int(self.n[i])}
        return out


class VoltageRange:
    """Running min / max of the finite U of a log against the model's calibrated voltage range
    (model-file version 2 ``voltage_range``); :meth:`warnings` gives one line per axis that left it."""

    def __init__(self, calibrated):
        self.calibrated = calibrated
        self.lo = np.full(2, np.inf)
        self.hi = np.full(2, -np.inf)

    def add(self, U) -> None:
        if self.calibrated is None or len(U) == 0:
            return
        U = np.asarray(U, float)
        ok = np.isfinite(U)
        self.lo = np.minimum(self.lo, np.min(U, axis=0, initial=np.inf, where=ok))
        self.hi = np.maximum(self.hi, np.max(U, axis=0, initial=-np.inf, where=ok))

    def warnings(self) -> list[str]:
        if self.calibrated is None:
            return []
        out = []
        for i, ax in enumerate(("Uy", "Uz")):
            lo, hi = self.calibrated[ax]
            tol = 1e-6 * max(1.0, hi - lo)
            if self.lo[i] < lo - tol or self.hi[i] > hi + tol:
                out.append(f"{ax} spans [{self.lo[i]:.4g}, {self.hi[i]:.4g}] V, outside [{lo:.4g}, {hi:.4g}] V")
        if not out:
            return []
        return ["the voltages leave the range the model was calibrated on (" + "; ".join(out)
                + "): the hysteresis model extrapolates there"]


class PlotBuffer:
    """Keeps a decimated copy (min/max per bin would need two passes; every k-th sample is enough for a
    look) of the series for --plot, bounded in memory."""

    def __init__(self, n_estimate: int):
        self.step = max(1, int(n_estimate) // PLOT_POINTS)
        self.parts: list[tuple] = []
        self.offset = 0

    def add(self, t, F_hat, delta, delta_hat, F):
        idx = np.arange((-self.offset) % self.step, len(t), self.step)
        self.offset += len(t)
        self.parts.append((t[idx], F_hat[idx], delta[idx], delta_hat[idx], None if F is None else F[idx]))

    def arrays(self):
        cat = [np.concatenate([p[i] for p in self.parts]) if self.parts else np.zeros((0,)) for i in range(4)]
        F = None if not self.parts or self.parts[0][4] is None else np.concatenate([p[4] for p in self.parts])
        return (*cat, F)


def write_summary(path: str, data) -> None:
    """``--summary``: ``data`` (one summary, or a list of them) as JSON, written atomically."""
    save_json(path, data, indent=2, error=PiezoUIOError)


class LogTally:
    """What the summary of one log counts while the log is estimated: the errors against the reference
    forces (``errors``, None without them), the voltages against the model's calibrated range
    (``voltages``), the samples the observer did not take as measured (``flagged``: status != 0), and the
    decimated series of ``--plot`` (``plot``, None without it; :meth:`plot_over`)."""

    def __init__(self, model, has_force: bool, plot: bool, n_estimate: int = 0):
        self.errors = ErrorAccumulator() if has_force else None
        self.voltages = VoltageRange(getattr(model, "voltage_range", None))
        self.flagged = 0
        self._plot = plot
        self.plot = PlotBuffer(n_estimate) if plot else None

    def plot_over(self, n_samples: int) -> None:
        """Start the ``--plot`` series anew, decimated for ``n_samples`` samples."""
        self.plot = PlotBuffer(n_samples) if self._plot else None

    def add(self, U, status) -> None:
        """One chunk's voltages U (n, 2) and the observer's status flags (n,)."""
        self.voltages.add(U)
        self.flagged += int(np.count_nonzero(status))

    def summary(self, log_path: str, output: str, method: str, stats, sample_time: float, warnings,
                extra: dict | None = None) -> dict:
        """The summary of the log (the object of ``--summary``; :func:`piezo_uio.pipeline.estimate.estimate_logs`
        documents its keys). ``stats``: the reader's (samples, invalid samples, duration); ``warnings``:
        the reader's; ``extra``: keys that follow ``method``."""
        warnings = list(warnings) + self.voltages.warnings()
        if self.flagged > stats.n_invalid:
            # finite but beyond the observer's input bound, or an update that would overflow: invalid too
            warnings.append(f"{self.flagged - stats.n_invalid} finite sample(s) treated as invalid: |U| or |y|, "
                            f"|z| beyond {INPUT_LIMIT:g} (V, um), or an update that would overflow")
        result = {
            "log": log_name(log_path),
            "output": "stdout" if output == "-" else os.path.basename(output),
            "method": method,
            **(extra or {}),
            "samples": int(stats.n_samples),
            "invalid_samples": int(max(self.flagged, stats.n_invalid)),
            "duration_s": float(stats.duration),
            "sample_time_s": float(sample_time),
            "warnings": warnings,
        }
        if self.errors is not None:
            result["errors"] = self.errors.result()
        return result

    def finish(self, result: dict, log_path: str, output: str, summary: str | None, plot: str | None, label: str,
               echo: Callable[[str], None] | None, quiet: bool, note: str = "") -> None:
        """The outputs of the log after its estimate: the ``--plot`` figure (titled ``LOG: label``), the
        ``--summary`` JSON, and the console lines (its warnings, then :func:`summary_line`)."""
        if plot:
            from piezo_uio.plots import save_estimate_plot

            t, F_hat, delta, delta_hat, F = self.plot.arrays()
            save_estimate_plot(plot, t, F_hat, delta, delta_hat, F, title=f"{result['log']}: {label}")
        if summary:
            write_summary(summary, result)
        if echo is not None and not quiet:
            for w in result["warnings"]:
                echo(f"warning: {log_path}: {w}")
            echo(summary_line(result, output, note=note))


def summary_line(result: dict, output: str | None = None, note: str = "") -> str:
    """The console line of one estimated log (the same for one log and for many, whatever --jobs):
    ``LOG: N samples, K invalid[, NOTE][; Fy error max A mN, RMS B mN; Fz ...] -> OUTPUT``."""
    line = f"{result['log']}: {result['samples']} samples, {result['invalid_samples']} invalid"
    if note:
        line += f", {note}"
    for ax, e in result.get("errors", {}).items():
        line += f"; {ax} error max {e['max_error_mN']:.4f} mN, RMS {e['rms_error_mN']:.4f} mN"
    return line + f" -> {output if output is not None else result['output']}"
