"""What the estimate pipeline writes: the options that choose the outputs, checked once, and the names
of the generated outputs (``--out-dir DIR/<log>.estimate.csv``, ``--plot P-<log>.png``).

``--out-dir`` writes each log's estimate in the format ``--format`` names (:data:`OUT_DIR_FORMATS`):
``csv`` (the default), ``npy``, ``mat`` (v5, or v7.3 beyond the v5 size limit) or ``parquet``, or
``input``: the log's own format where the outputs have it (a CSV, .npy, .mat or Parquet log), else CSV
(MDF, TDMS, HDF5, Feather logs, standard input)."""

from __future__ import annotations

import os
from typing import Sequence

from piezo_uio.errors import PiezoUIOError, UsageError
from piezo_uio.files.outputs import output_format

__all__ = ["ESTIMATE_SUFFIX", "SMOOTHED_SUFFIX", "OUT_DIR_FORMATS", "check_options", "estimate_outputs", "log_name",
           "output_stems", "out_dir_output", "out_dir_format", "plot_path_for"]

ESTIMATE_SUFFIX = ".estimate.csv"  #: the ``--out-dir`` output of ``estimate``
SMOOTHED_SUFFIX = ".smoothed.csv"  #: the ``--out-dir`` output of ``estimate --smooth``
#: the ``--format`` of ``--out-dir`` outputs ("input": the log's own where it is one of the others, else csv)
OUT_DIR_FORMATS = ("csv", "npy", "mat", "parquet", "input")


def check_options(logs: Sequence[str], output: str | None, out_dir: str | None, jobs: int = 1,
                  smooth: bool = False, out_format: str | None = None) -> None:
    """The option rules of ``estimate`` (one log to ``-o``, or logs to ``--out-dir`` in ``--format``
    ``out_format``; ``--jobs``): a :class:`~piezo_uio.errors.UsageError` (exit code 2 on the command line)
    naming the options."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise UsageError(f"--jobs: must be an integer >= 1, got {jobs!r}")
    if out_format is not None and out_format not in OUT_DIR_FORMATS:
        raise UsageError(f"--format: expected one of {', '.join(OUT_DIR_FORMATS)}, got {out_format!r}")
    if out_format is not None and output is not None:
        raise UsageError("estimate: --format is for --out-dir; the format of -o OUT is its extension")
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


def out_dir_format(log: str, out_format: str | None = None) -> str:
    """The format of one log's ``--out-dir`` output: ``out_format`` (None: csv), "input" resolved to the
    log's own format where it is csv, npy, mat or parquet, else csv."""
    fmt = out_format or "csv"
    if fmt not in OUT_DIR_FORMATS:
        raise UsageError(f"--format: expected one of {', '.join(OUT_DIR_FORMATS)}, got {fmt!r}")
    if fmt != "input":
        return fmt
    if log == "-":
        return "csv"
    from piezo_uio.logs.formats import FORMAT_EXTENSIONS

    low = log.lower()
    own = "csv" if low.endswith(".gz") else FORMAT_EXTENSIONS.get(os.path.splitext(low)[1])
    return own if own in OUT_DIR_FORMATS else "csv"


def out_dir_output(out_dir: str, log: str, suffix: str = ESTIMATE_SUFFIX, out_format: str | None = None) -> str:
    """The ``--out-dir`` output of one log: ``DIR/<stem><suffix>``, its extension that of the format
    (:func:`out_dir_format`)."""
    base = os.path.splitext(suffix)[0]
    return os.path.join(out_dir, output_stems([log])[0] + base + "." + out_dir_format(log, out_format))


def estimate_outputs(logs: Sequence[str], output: str | None = None, out_dir: str | None = None,
                     summary: str | None = None, plot: str | None = None,
                     suffix: str = ESTIMATE_SUFFIX, out_format: str | None = None) -> list[tuple[str, str]]:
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
        for log, name in zip(logs, output_stems(logs)):
            outs.append(("--out-dir", out_dir_output(out_dir, log, suffix, out_format)))
            if plot:
                outs.append(("--plot", plot_path_for(plot, name)))
    if summary:
        output_format(summary, "json", "--summary")
        outs.append(("--summary", summary))
    return outs
