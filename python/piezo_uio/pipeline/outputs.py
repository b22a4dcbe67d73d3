"""What the estimate pipeline writes: the options that choose the outputs, checked once, and the names
of the generated outputs (``--out-dir DIR/<log>.estimate.csv``, ``--plot P-<log>.png``)."""

from __future__ import annotations

import os
from typing import Sequence

from piezo_uio.errors import PiezoUIOError, UsageError
from piezo_uio.files.outputs import output_format

__all__ = ["ESTIMATE_SUFFIX", "SMOOTHED_SUFFIX", "check_options", "estimate_outputs", "log_name", "output_stems",
           "out_dir_output", "plot_path_for"]

ESTIMATE_SUFFIX = ".estimate.csv"  #: the ``--out-dir`` output of ``estimate``
SMOOTHED_SUFFIX = ".smoothed.csv"  #: the ``--out-dir`` output of ``estimate --smooth``


def check_options(logs: Sequence[str], output: str | None, out_dir: str | None, jobs: int = 1,
                  smooth: bool = False) -> None:
    """The option rules of ``estimate`` (one log to ``-o``, or logs to ``--out-dir``; ``--jobs``): a
    :class:`~piezo_uio.errors.UsageError` (exit code 2 on the command line) naming the options."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise UsageError(f"--jobs: must be an integer >= 1, got {jobs!r}")
    if output is not None and out_dir is not None:
        raise UsageError("estimate: give -o OUT (one log) or --out-dir DIR, not both")
    if output is None and out_dir is None:
        raise UsageError("estimate: give -o OUT (one log) or --out-dir DIR")
    if output is not None and len(logs) != 1:
        raise UsageError("estimate: -o takes one log; use --out-dir for several")
    if list(logs).count("-") > 1:
        raise UsageError("estimate: standard input ('-') can be read once")
    if smooth and jobs != 1:
        raise UsageError("estimate --smooth: one log at a time (--jobs 1)")


def plot_path_for(plot: str, log_name: str) -> str:
    """``--plot P.png`` with several logs: one figure per log, ``P-<log>.png`` next to P."""
    root, ext = os.path.splitext(plot)
    return f"{root}-{log_name}{ext or '.png'}"


def log_name(log: str) -> str:
    """The name of a log in summaries and console lines: its file name, "stdin" for ``-``."""
    return "stdin" if log == "-" else os.path.basename(log)


def output_stems(logs: Sequence[str]) -> list[str]:
    """The stem of each log's ``--out-dir`` output (its file name without the extension; "stdin")."""
    return ["stdin" if p == "-" else os.path.splitext(os.path.basename(p))[0] for p in logs]


def out_dir_output(out_dir: str, log: str, suffix: str = ESTIMATE_SUFFIX) -> str:
    """The ``--out-dir`` output of one log: ``DIR/<stem><suffix>``."""
    return os.path.join(out_dir, output_stems([log])[0] + suffix)


def estimate_outputs(logs: Sequence[str], output: str | None = None, out_dir: str | None = None,
                     summary: str | None = None, plot: str | None = None,
                     suffix: str = ESTIMATE_SUFFIX) -> list[tuple[str, str]]:
    """Every file :func:`estimate_logs` would write, as (option, path) pairs (``--out-dir``'s generated
    names included), for :func:`piezo_uio.files.outputs.check_paths`; checks each one's format by extension."""
    outs: list[tuple[str, str]] = []
    if output is not None:
        output_format(output, "table", "-o")
        outs.append(("-o", output))
        if plot:
            output_format(plot, "plot", "--plot")
            outs.append(("--plot", plot))
    elif out_dir is not None:
        if plot:
            output_format(plot, "plot", "--plot")
        if os.path.lexists(out_dir) and not os.path.isdir(out_dir):
            raise PiezoUIOError(f"--out-dir {out_dir}: exists and is not a directory")
        for name in output_stems(logs):
            outs.append(("--out-dir", os.path.join(out_dir, name + suffix)))
            if plot:
                outs.append(("--plot", plot_path_for(plot, name)))
    if summary:
        output_format(summary, "json", "--summary")
        outs.append(("--summary", summary))
    return outs
