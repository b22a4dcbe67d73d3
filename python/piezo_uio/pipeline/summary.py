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
           "summary_line", "echo_warnings", "new_outputs"]

PLOT_POINTS = 20_000  #: at most about this many points per curve in --plot (every k-th sample beyond)
_AXES = ("Fy", "Fz")


@dataclass
class ErrorAccumulator:
    """Running per-axis max |error| and RMS error of F_hat against F over valid samples.

    The sum of squares is kept as ``scale**2 * sq`` (per axis): a chunk whose plain sum of squares
    overflows float64 (errors beyond about 1e154 mN, e.g. a reference force of 1e308) is summed again
    scaled by its largest error, so that the RMS is the true, finite one; :attr:`scaled` says on which
    axes that happened (the summary then has a warning)."""

    n: np.ndarray = field(default_factory=lambda: np.zeros(2))
    sq: np.ndarray = field(default_factory=lambda: np.zeros(2))
    max: np.ndarray = field(default_factory=lambda: np.zeros(2))
    scale: np.ndarray = field(default_factory=lambda: np.ones(2))
    scaled: list = field(default_factory=list)

    def add(self, F: np.ndarray, F_hat: np.ndarray, valid: np.ndarray) -> None:
        """Add the samples of one chunk: F, F_hat (n, 2) (any strides), valid (n,) bool or 0/1."""
        from piezo_uio import _core

        self.absorb(np.concatenate(_core.error_sums(F, F_hat, valid)), F, F_hat, valid)

    def absorb(self, sums: np.ndarray, F=None, F_hat=None, valid=None) -> None:
        """Add sums accumulated elsewhere (``Estimator.run_rows(..., F=, errors=sums)``): the (6,) array
        [count y, count z, sum of squares y, z, max |error| y, z], of the samples F, F_hat (n, 2), valid
        (n,) when given (needed to sum again, scaled, an axis whose sum of squares overflowed)."""
        self.n += sums[0:2]
        self.max = np.maximum(self.max, sums[4:6])
        for i in range(2):
            sq, scale = float(sums[2 + i]), 1.0
            if not math.isfinite(sq) and math.isfinite(float(sums[4 + i])) and F is not None:
                sq, scale = _scaled_squares(F[:, i], F_hat[:, i], valid, float(sums[4 + i]))
                if _AXES[i] not in self.scaled:
                    self.scaled.append(_AXES[i])
            self._add_squares(i, sq, scale)

    def _add_squares(self, i: int, sq: float, scale: float) -> None:
        """sq * scale**2 added to axis i's scale**2 * sq, in the larger of the two scales."""
        m = max(float(self.scale[i]), scale)
        self.sq[i] = self.sq[i] * (self.scale[i] / m) ** 2 + sq * (scale / m) ** 2
        self.scale[i] = m

    def result(self) -> dict:
        out = {}
        for i, ax in enumerate(_AXES):
            if self.n[i] > 0:
                rms = float(self.scale[i]) * math.sqrt(self.sq[i] / self.n[i])
                out[ax] = {"max_error_mN": float(self.max[i]), "rms_error_mN": rms, "samples": int(self.n[i])}
        return out

    def warnings(self) -> list[str]:
        return [f"the sum of squares of the {ax} errors overflows float64 (errors up to "
                f"{float(self.max[i]):.3g} mN against the reference force): its RMS was summed scaled"
                for i, ax in enumerate(_AXES) if ax in self.scaled]


def _scaled_squares(F, F_hat, valid, largest: float) -> tuple[float, float]:
    """(sum((e / largest)**2), largest) over the valid samples of one axis: e = F_hat - F."""
    ok = np.asarray(valid, bool)
    e = (np.asarray(F_hat, float)[ok] - np.asarray(F, float)[ok])
    with np.errstate(over="ignore", invalid="ignore"):
        e = e[np.isfinite(e)] / largest
    return float(np.dot(e, e)), largest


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
        if self.errors is not None:
            warnings += self.errors.warnings()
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
               echo: Callable[[str], None] | None, quiet: bool, note: str = "", fresh=()) -> None:
        """The outputs of the log after its estimate: the ``--plot`` figure (titled ``LOG: label``), the
        ``--summary`` JSON, and the console lines (its warnings, then :func:`summary_line`). ``fresh``: the
        outputs that did not exist before the command (:func:`new_outputs`): when the figure or the
        summary cannot be written (a full disk), those already written are removed again, so that a
        failed command leaves nothing new behind."""
        try:
            if plot:
                from piezo_uio.plots import save_estimate_plot

                t, F_hat, delta, delta_hat, F = self.plot.arrays()
                save_estimate_plot(plot, t, F_hat, delta, delta_hat, F, title=f"{result['log']}: {label}")
            if summary:
                write_summary(summary, result)
        except BaseException:
            for p in fresh:
                try:
                    if os.path.isfile(p) and not os.path.islink(p):
                        os.unlink(p)
                except OSError:
                    pass
            raise
        if echo is not None:
            echo_warnings(result, log_path, echo, quiet)
            if not quiet:
                echo(summary_line(result, output, note=note))


def new_outputs(*paths) -> list[str]:
    """The regular-file outputs among ``paths`` that do not exist yet (None, ``-``, devices and existing
    files left out): what :meth:`LogTally.finish` may remove again when a later output fails."""
    return [p for p in paths if p and p != "-" and not os.path.lexists(p)]


def echo_warnings(result: dict, log_path: str, echo: Callable[[str], None], quiet: bool) -> None:
    """The warnings of one log's summary: with the console lines (``echo``), or with ``quiet`` (``-q``:
    errors and warnings only) on standard error, where the log readers' warnings go too."""
    import sys

    for w in result.get("warnings", ()):
        named = w.startswith(f"{log_path}: ")  # (a reader's warning names the log already)
        if quiet:
            if not named:  # (a reader's warning is on stderr already: its logger printed it)
                print(f"piezo-uio: warning: {log_path}: {w}", file=sys.stderr, flush=True)
        else:
            echo(f"warning: {w}" if named else f"warning: {log_path}: {w}")


def summary_line(result: dict, output: str | None = None, note: str = "") -> str:
    """The console line of one estimated log (the same for one log and for many, whatever --jobs):
    ``LOG: N samples, K invalid[, NOTE][; Fy error max A mN, RMS B mN; Fz ...] -> OUTPUT``."""
    line = f"{result['log']}: {result['samples']} samples, {result['invalid_samples']} invalid"
    if note:
        line += f", {note}"
    for ax, e in result.get("errors", {}).items():
        line += f"; {ax} error max {_mN(e['max_error_mN'])} mN, RMS {_mN(e['rms_error_mN'])} mN"
    return line + f" -> {output if output is not None else result['output']}"


def _mN(v) -> str:
    """A force figure of the console line: 4 decimals, or 4 significant digits beyond 1e6 mN (never a
    300-digit number), "n/a" for a figure that is not a number."""
    if v is None or not math.isfinite(v):
        return "n/a"
    return f"{v:.4f}" if abs(v) < 1e6 else f"{v:.4g}"
