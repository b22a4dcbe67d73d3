"""``piezo-uio`` (also ``python -m piezo_uio``): the command-line tool.

    piezo-uio demo --out DIR                        the paper's experiments in simulation (built-in model)
    piezo-uio simulate MODEL IN -o OUT              plant response (y, z) to the U and F columns of IN
    piezo-uio identify ... -o MODEL.json            model from calibration logs
    piezo-uio design MODEL -o OBS.json [...]        observer gains and the design report
    piezo-uio estimate OBS|MODEL LOG... -o OUT      force and state estimates
    piezo-uio export-header OBS|MODEL -o H.hpp      constexpr parameters for a firmware build
    piezo-uio export-fmu OBS|MODEL -o F.fmu         an FMI 2.0 co-simulation FMU (Simulink, dSPACE, FMI tools)
    piezo-uio excitation -o DIR|FILE                the recommended calibration voltage profiles (CSV, .mat, ...)

MODEL is a model file or ``paper`` (the built-in model); where an observer is expected, a model designs
the default observer on the fly. ``-v`` / ``-q`` go before or after the command. Errors are one line on
stderr, exit code 2 for bad usage and 1 for bad input, 128 + the signal number when interrupted (SIGINT,
SIGTERM, SIGHUP); nothing half-written is left behind, no output may be an input, and the format of every
output follows its extension (docs/robustness.md).
"""

from __future__ import annotations

import argparse
import functools
import logging
import math
import os
import sys
from typing import Sequence

from piezo_uio import __version__
from piezo_uio.cli_help import Formatter, LevelFormatter, add_help_options, finish_help, folder_mb, more
from piezo_uio.cli_help import warnings_only as _warnings_only
from piezo_uio.errors import NamingFile, PiezoUIOError, UsageError

_LOG = logging.getLogger("piezo_uio")

DEFAULT_NOISE_UM = 0.005  #: displacement sensor noise RMS [um] of a design when --noise is not given

#: The PNGs that ``identify --out-dir DIR`` writes (identify._figures), checked against the inputs.
REPORT_FIGURES = ("identify_steps.png", "identify_hysteresis.png", "identify_compliance.png")


_ECHO = {"stream": None}  # where the status lines go: stdout, or stderr when an output is stdout ("-")


def _echo(msg: str) -> None:
    print(msg, flush=True, file=_ECHO["stream"] or sys.stdout)


def _check_paths(inputs, outputs) -> None:
    """Every output against every input and every other output (the same file, not just the same name),
    before anything is written; status lines go to stderr when an output is standard output."""
    from piezo_uio.files.outputs import check_paths

    check_paths(inputs, outputs)
    if any(p == "-" for _label, p in outputs):
        _ECHO["stream"] = sys.stderr


def _load_model(spec: str):
    from piezo_uio.model.loader import load_model

    with NamingFile(spec):
        return load_model(spec)


# ------------------------------------------------------------------------------------------- simulate
def cmd_simulate(args) -> int:
    import numpy as np

    from piezo_uio.files.outputs import output_format
    from piezo_uio.hysteresis.front_end import model_ranges
    from piezo_uio.limits import INPUT_LIMIT
    from piezo_uio.logs import LogChunk, read_log, write_npy
    from piezo_uio.logs.table_writer import write_table
    from piezo_uio.runtime.plant import Plant

    fmt = output_format(args.output, "table")
    _check_paths([("MODEL", args.model), ("IN", args.input)], [("-o", args.output)])
    model = _load_model(args.model)
    log = read_log(args.input, columns=args.columns, required=("t", "Uy", "Uz"),
                   expected_ts=model.sample_time, ranges=model_ranges(model))
    U = log.U
    F = log.F if log.F is not None else np.zeros_like(U)
    with NamingFile(args.model):
        delta, status = Plant(model).simulate_with_status(U, F)
    held = int(np.count_nonzero(status))
    if held:  # (a sample beyond the input limit or not finite: held, as the observers hold it)
        first = int(np.flatnonzero(status)[0])
        print(f"piezo-uio: warning: {args.input}: {held} sample(s) with U or F not finite or beyond "
              f"+-{INPUT_LIMIT:g} (V, mN) held at the last valid value, the first at t = {log.t[first]:g} s",
              file=sys.stderr)
    if fmt == "npy":  # the binary log format (columns t, Uy, Uz, y, z, Fy, Fz): estimate reads it as it is
        write_npy(args.output, LogChunk(log.t, U, delta, F, 0))
    else:
        cols = [log.t, U[:, 0], U[:, 1], F[:, 0], F[:, 1], delta[:, 0], delta[:, 1]]
        write_table(args.output, ["t", "Uy", "Uz", "Fy", "Fz", "y", "z"], [np.column_stack(cols)])
    if not args.quiet:
        _echo(f"simulate: {len(log.t)} samples -> {args.output}")
    return 0


# ----------------------------------------------------------------------------------------------- demo
def cmd_demo(args) -> int:
    from piezo_uio.sim.demo import run_demo

    if os.path.lexists(args.out_dir) and not os.path.isdir(args.out_dir):
        raise PiezoUIOError(f"--out-dir {args.out_dir}: exists and is not a directory")

    echo = _warnings_only if args.quiet else _echo  # (-q: the warnings still, on stderr)
    estimation = None
    if not args.no_estimation:
        from piezo_uio.sim.demo_estimation import estimation_demo as estimation
    run_demo(args.out_dir, _load_model("paper"), echo=echo, estimation=estimation)
    if not args.no_estimation and not args.no_end_to_end:
        from piezo_uio.sim.labsim import end_to_end

        echo("End to end on a lab-like plant (not in the model class): calibration logs -> identify -> "
             "design -> estimate")
        where = os.path.join(args.out_dir, "end_to_end")
        e2e = end_to_end(where, echo=echo)
        echo("wrote: " + ", ".join(os.path.relpath(f, args.out_dir) for f in e2e) + f" in {args.out_dir}")
        echo(f"and the lab-like logs ({folder_mb(os.path.join(where, 'lab_logs')):.0f} MB of CSV, for identify and "
             f"estimate by hand) in {os.path.join(where, 'lab_logs')}, the model in "
             f"{os.path.join(where, 'identified_model.json')}")
    return 0


# --------------------------------------------------------------------------------------------- design
_DESIGN_OPTIONS = (("method", "--method"), ("bandwidth", "--bandwidth"), ("noise", "--noise"), ("tau_f", "--tau-f"))


def _design_kwargs(args) -> dict:
    kw = {"method": args.method or "auto", "noise_rms": DEFAULT_NOISE_UM if args.noise is None else args.noise}
    if args.bandwidth is not None:
        kw["bandwidth"] = args.bandwidth
    if args.tau_f is not None:
        kw["tau_f"] = args.tau_f
    return kw


def cmd_design(args) -> int:
    from piezo_uio.files.outputs import output_format
    from piezo_uio.observer.design import design_observer
    from piezo_uio.observer.report import format_design_report

    output_format(args.output, "json")
    _check_paths([("MODEL", args.model)], [("-o", args.output)])
    model = _load_model(args.model)
    with NamingFile(args.model, numeric=True):
        obs = design_observer(model, **_design_kwargs(args))
    obs.save(args.output)
    if not args.quiet:
        _echo(format_design_report(obs.report))
        _echo(f"design: {obs.method} observer -> {args.output}")
    return 0


# ------------------------------------------------------------------------------------------- estimate
def _load_observer_or_design(spec: str, args):
    from piezo_uio.observer.design import design_observer
    from piezo_uio.observer.file import FORMAT, load_observer

    if spec != "paper" and os.path.isfile(spec):
        from piezo_uio.files.jsonfile import load_json

        head = load_json(spec, PiezoUIOError, "model or observer file")
        if isinstance(head, dict) and head.get("format") == FORMAT:
            given = [opt for name, opt in _DESIGN_OPTIONS if getattr(args, name, None) is not None]
            if given:
                raise UsageError(f"{spec}: an observer file is already designed; {', '.join(given)} would be "
                                 "ignored: run 'piezo-uio design MODEL' with them, or pass the model file instead")
            with NamingFile(spec):
                return load_observer(spec)
    model = _load_model(spec)
    with NamingFile(spec, numeric=True):
        return design_observer(model, **_design_kwargs(args))


def cmd_estimate(args) -> int:
    from piezo_uio.pipeline.estimate import estimate_logs
    from piezo_uio.pipeline.outputs import ESTIMATE_SUFFIX, SMOOTHED_SUFFIX, check_options, estimate_outputs

    check_options(args.logs, args.output, args.out_dir, args.jobs, args.smooth, args.format)
    initial_force = _initial_force(args)  # (a bad option before any file is opened)
    # every output (generated names included) against every input, before anything is read or written
    outs = estimate_outputs(args.logs, output=args.output, out_dir=args.out_dir, summary=args.summary,
                            plot=args.plot, suffix=SMOOTHED_SUFFIX if args.smooth else ESTIMATE_SUFFIX,
                            out_format=args.format)
    _check_paths([("OBS", args.observer)] + [("LOG", p) for p in args.logs], outs)
    observer = _load_observer_or_design(args.observer, args)
    if args.smooth:  # the smoother's model, checked once here: one it cannot be designed on is one line naming the file
        from piezo_uio.observer.smoother import SmootherModel

        with NamingFile(args.observer, numeric=True):
            SmootherModel(observer)
    estimate_logs(observer, args.logs, output=args.output, out_dir=args.out_dir, summary=args.summary,
                  plot=args.plot, columns=args.columns, jobs=args.jobs, quiet=args.quiet,
                  resample=args.resample, echo=_echo, states=not args.no_states, smooth=args.smooth,
                  out_format=args.format,
                  initial_state="demagnetised" if args.initial_state == "zero" else "estimate",
                  initial_force=initial_force)
    return 0


def _initial_force(args):
    """--initial-force FY,FZ [mN] -> (2,) floats, or None; refused with --initial-state zero."""
    if args.initial_force is None:
        return None
    parts = args.initial_force.split(",")
    try:
        f = [float(x) for x in parts]
    except ValueError:
        f = []
    if len(f) != 2 or not all(math.isfinite(x) for x in f):
        raise UsageError(f"--initial-force: expected FY,FZ, two finite numbers in mN, got {args.initial_force!r}")
    if args.initial_state == "zero":
        raise UsageError("--initial-force needs --initial-state estimate (the known force explains the start)")
    return f


# ------------------------------------------------------------------------------------------- identify
def cmd_identify(args) -> int:
    from piezo_uio.files.outputs import output_format
    from piezo_uio.logs.progress import Stages

    output_format(args.output, "json")
    pushes = [("--push-y", args.push_y), ("--push-z", args.push_z)]
    if args.compliance is None and not all(p for _o, p in pushes):
        missing = " and ".join(o for o, p in pushes if not p)
        raise UsageError(f"identify: give {missing} (push logs with a reference force sensor), or a known "
                         "compliance with --compliance FILE|Cyy,Cyz,Czy,Czz")
    logs = [("--step-y", args.step_y), ("--step-z", args.step_z), ("--quasistatic-y", args.quasistatic_y),
            ("--quasistatic-z", args.quasistatic_z)] + [(o, p) for o, p in pushes if p]
    if args.compliance is not None and os.path.exists(args.compliance):
        logs.append(("--compliance", args.compliance))
    outs = [("-o", args.output)]
    if args.out_dir:
        if os.path.lexists(args.out_dir) and not os.path.isdir(args.out_dir):
            raise PiezoUIOError(f"--out-dir {args.out_dir}: exists and is not a directory")
        outs += [("--out-dir", os.path.join(args.out_dir, f)) for f in REPORT_FIGURES]
    _check_paths(logs, outs)  # (before the fitting code is even imported: a bad path fails at once)
    compliance = None
    if args.compliance is not None:
        from piezo_uio.identification.compliance import known_compliance

        with NamingFile(args.compliance):
            compliance = known_compliance(args.compliance)
    from piezo_uio.identification.identify import identify_model
    from piezo_uio.identification.report import format_identification_report

    with Stages("identify", quiet=args.quiet) as stages:
        model, report = identify_model(args.step_y, args.step_z, args.quasistatic_y, args.quasistatic_z,
                                       args.push_y, args.push_z, n_hysterons=args.hysterons, order=args.order,
                                       report_dir=args.out_dir, method=args.method, columns=args.columns,
                                       hysteresis=args.hysteresis, compliance=compliance, stages=stages)
        stages.start("writing the model")
        model.save(args.output)
    for w in report.get("warnings") or ():  # (on stderr, -q or not; the printed report leaves them out)
        print(f"piezo-uio: warning: {w}", file=sys.stderr)
    if not args.quiet:
        _echo(format_identification_report(report, warnings=False))
        _echo(f"identify: model -> {args.output}" + (f", figures in {args.out_dir}" if args.out_dir else ""))
    return 0


# ----------------------------------------------------------------------------------------- excitation
def cmd_excitation(args) -> int:
    from piezo_uio.identification.excitation import write_profiles
    from piezo_uio.logs.table_writer import TABLE_EXTENSIONS

    if (args.output is None) == (args.out_dir is None):
        raise UsageError("excitation: give --out-dir DIR (every profile) or -o FILE (one profile), not "
                         + ("both" if args.output else "neither"))
    if args.out_dir is not None and os.path.splitext(args.out_dir)[1].lower() in TABLE_EXTENSIONS:
        raise UsageError(f"--out-dir {args.out_dir}: names a file; -o FILE writes one profile")
    if args.output == "-":  # (the profile on standard output: the status line on stderr)
        _ECHO["stream"] = sys.stderr
    paths = write_profiles(args.out_dir or args.output, profile=args.profile, sample_time=args.sample_time,
                           amplitude=args.amplitude, frequency=args.frequency, periods=args.periods,
                           hold=args.hold, step=args.step)
    if not args.quiet:
        _echo("excitation: " + ", ".join(paths))
    return 0


# -------------------------------------------------------------------------------------- export-header
def _export_observer(args, kind: str, write):
    """export-header / export-fmu: the output's extension and paths checked, the observer loaded (or
    designed from a model), ``write(observer, path, scalar=...)``. Returns the observer."""
    from piezo_uio.files.outputs import output_format

    output_format(args.output, kind)
    _check_paths([("OBS", args.observer)], [("-o", args.output)])
    observer = _load_observer_or_design(args.observer, args)
    write(observer, args.output, scalar=args.scalar)
    return observer


def cmd_export_header(args) -> int:
    from piezo_uio.export.header import export_header

    where = "" if args.observer == "paper" else args.observer  # (the observer's file named in errors)
    _export_observer(args, "header", functools.partial(export_header, where=where))
    if not args.quiet:
        _echo(f"export-header: {args.scalar} parameters -> {args.output}")
    return 0


# ----------------------------------------------------------------------------------------------- export-fmu
def cmd_export_fmu(args) -> int:
    from piezo_uio.export.fmu import export_fmu

    observer = _export_observer(args, "fmu", export_fmu)
    if not args.quiet:
        _echo(f"export-fmu: FMI 2.0 co-simulation FMU ({args.scalar}, step {observer.model.sample_time:g} s) "
              f"-> {args.output}")
    return 0


# ----------------------------------------------------------------------------------------------- main
_COLUMNS_HELP = "other names: y=disp_y,Uy=V1, a path, rec.Y(3), data:4 (default: none)"

#: -v / -q per command: what they change there (-q never hides a warning)
_VERBOSE_HELP = {
    "model": "also notes, e.g. DC normalisation (default: off)",
    "demo": "also notes, e.g. DC normalisation (default: off)",
    "none": more("accepted; this command has no notes (default: off)"),
}
_QUIET_HELP = {
    "report": "no report, errors and warnings only (default: off)",
    "lines": "errors and warnings only (default: off)",
}


def _common_options(q: argparse.ArgumentParser, top: bool, verbose: str = "model", quiet: str = "lines") -> None:
    """-v / -q, accepted before the subcommand and after it (``piezo-uio -v estimate ...`` and
    ``piezo-uio estimate ... -v``). On the subcommands the default is SUPPRESS, so that an option given
    before the subcommand is not reset by the subcommand's default."""
    kw = {} if top else {"default": argparse.SUPPRESS}
    vhelp = "also notes (default: off)" if top else _VERBOSE_HELP[verbose]
    qhelp = "errors and warnings only (default: off)" if top else _QUIET_HELP[quiet]
    q.add_argument("-v", "--verbose", action="store_true", help=vhelp, **kw)
    q.add_argument("-q", "--quiet", action="store_true", help=qhelp, **kw)


def _design_options(q, short: bool = True) -> None:
    """The design options of the commands that take OBS|MODEL (a model is designed now; an observer file
    is already designed, and these options are refused with it)."""
    q.add_argument("--method", default=None, choices=["auto", "uio", "inverse", "kalman"], metavar="M",
                   help="uio (the paper's), inverse, kalman or auto (default auto)")
    q.add_argument("--bandwidth", type=float, metavar="HZ",
                   help="force bandwidth [Hz] vs noise (default 40, kalman 25)")
    q.add_argument("--noise", type=float, default=None, metavar="UM",
                   help=more(f"displacement sensor noise RMS [um] (default {DEFAULT_NOISE_UM:g})"))
    q.add_argument("--tau-f", type=float, metavar="S",
                   help=more("the paper's Eq. 12 force filter [s], e.g. 5e-5 (default: none)"))


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="piezo-uio", formatter_class=functools.partial(Formatter, max_help_position=18),
                                description="Tip force of a 2-DoF piezo cantilever without a force sensor.",
                                epilog="'piezo-uio COMMAND --help': a command's options. MODEL: a model file "
                                       "or 'paper'; OBS: an observer file.")
    p.add_argument("--version", action="version", version=f"piezo-uio {__version__}")
    _common_options(p, top=True)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    def add(name: str, verbose: str = "model", quiet: str = "lines", **kw) -> argparse.ArgumentParser:
        q = sub.add_parser(name, formatter_class=Formatter, add_help=False, **kw)
        add_help_options(q)
        _common_options(q, top=False, verbose=verbose, quiet=quiet)
        return q

    d = add("demo", verbose="demo", help="the paper's experiments in simulation")
    d.add_argument("--out-dir", "--out", default="piezo_uio_demo", metavar="DIR",
                   help="output folder: PNG figures, the lab logs (~77 MB) (default %(default)s)")
    d.add_argument("--no-estimation", action="store_true",
                   help="calibration experiments only (Figs. 2, 3) (default: force estimation too)")
    d.add_argument("--no-end-to-end", action="store_true",
                   help="skip the lab-like end to end (logs, identify, design, estimate; ~1 min) (default: "
                        "run it)")
    d.set_defaults(func=cmd_demo)

    s = add("simulate", help="the plant's response to a log's U (and F)")
    s.add_argument("model", metavar="MODEL", help="model file, or 'paper'")
    s.add_argument("input", metavar="IN", help="log with t, Uy, Uz, optionally Fy, Fz ('-': CSV on stdin)")
    s.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="log t, Uy, Uz, Fy, Fz, y, z: .csv, .npy, .mat or .parquet; '-': stdout")
    s.add_argument("--columns", metavar="MAP", help=_COLUMNS_HELP)
    s.set_defaults(func=cmd_simulate)

    g = add("design", quiet="report", help="an observer from a model, and its report")
    g.add_argument("model", metavar="MODEL", help="model file, or 'paper'")
    g.add_argument("-o", "--output", required=True, metavar="OUT", help="observer file (.json; '-': stdout)")
    _design_options(g)
    g.set_defaults(func=cmd_design)

    e = add("estimate", help="forces and states from logs")
    e.add_argument("observer", metavar="OBS|MODEL", help="observer file, or model / 'paper' (designed now)")
    e.add_argument("logs", nargs="+", metavar="LOG", help="logs (CSV, .mat, .npy, ...; '-': CSV on stdin)")
    e.add_argument("-o", "--output", metavar="OUT",
                   help="one log: .csv, .npy, .mat, .parquet, '-' (no default: -o or --out-dir)")
    e.add_argument("--out-dir", metavar="DIR", help="DIR/<log>.estimate.csv per log (no default)")
    e.add_argument("--format", choices=("csv", "npy", "mat", "parquet", "input"), metavar="FMT",
                   help=more("--out-dir: csv, npy, mat, parquet or input: the log's own (default csv)"))
    e.add_argument("--summary", metavar="S.json", help="JSON summary, errors if Fy, Fz (default: none)")
    e.add_argument("--plot", metavar="P.png", help="figure; several logs: P-<log>.png (default: none)")
    e.add_argument("--jobs", type=int, default=1, metavar="N", help=more("logs in parallel (default %(default)s)"))
    e.add_argument("--smooth", action="store_true",
                   help=more("offline RTS smoother: no lag, not causal (default: causal observer)"))
    e.add_argument("--columns", metavar="MAP", help=more(_COLUMNS_HELP))
    e.add_argument("--resample", action="store_true", help=more("resample a log of another Ts (default: refuse)"))
    e.add_argument("--no-states", action="store_true", help=more("no state columns x1..xn (default: written)"))
    e.add_argument("--initial-state", choices=["estimate", "zero"], default="estimate", metavar="S",
                   help="estimate (found at rest) or zero (default %(default)s)")
    e.add_argument("--initial-force", metavar="F", help=more("known start contact force FY,FZ [mN] (default: none)"))
    _design_options(e)
    e.set_defaults(func=cmd_estimate)

    i = add("identify", verbose="none", quiet="report",
            help="a model from calibration logs (paper Section 3)")
    for opt, alias, req, what in (
            ("--step-y", None, True, "5 V step on Uy"), ("--step-z", None, True, "5 V step on Uz"),
            ("--quasistatic-y", "--sine-y", True, "quasi-static Uy (excitation quasistatic-y)"),
            ("--quasistatic-z", "--sine-z", True, "quasi-static Uz"),
            ("--push-y", None, False, "pushes in y at U = 0, with Fy, Fz"),
            ("--push-z", None, False, "pushes in z at U = 0, with Fy, Fz")):
        i.add_argument(opt, *([alias] if alias else []), required=req, metavar="LOG",
                       help=f"log: {what}" + ("" if req else " (default: none)"))
    i.add_argument("--compliance", metavar="FILE|C",
                   help="known s_p: a model/observer file or Cyy,Cyz,Czy,Czz [um/mN] (default: pushes)")
    i.add_argument("-o", "--output", required=True, metavar="OUT", help="model file to write (.json)")
    i.add_argument("--out-dir", "--report", metavar="DIR", help="report figures, measured vs model (default: none)")
    i.add_argument("--hysteresis", default="auto", metavar="CLASSES",
                   help=more("Gamma classes, chosen by held-out error: auto (pi, api, everett, each with and "
                             "without creep) or a list of pi, api, preisach, everett[+creep] (default auto)"))
    i.add_argument("--hysterons", type=int, default=None, metavar="N",
                   help=more("hysterons per PI / asymmetric PI (default: chosen by held-out error)"))
    i.add_argument("--order", type=int, default=None, metavar="N",
                   help=more("order of each D_ij (default: 3 or 4, the best invertible fit)"))
    i.add_argument("--method", default="auto", choices=["auto", "armax", "oe"],
                   help=more("step fit: ARMAX, output error, or the best invertible of both (default auto)"))
    i.add_argument("--columns", metavar="MAP", help=more(_COLUMNS_HELP))
    i.set_defaults(func=cmd_identify)

    c = add("excitation", verbose="none",
            help="the recommended calibration voltage profiles")
    c.add_argument("--out-dir", metavar="DIR", help="every profile as DIR/NAME.csv (no default: it or -o)")
    c.add_argument("-o", "--output", metavar="FILE", help="one profile: .csv, .npy, .mat or .parquet (no default)")
    c.add_argument("--profile", choices=["quasistatic-y", "quasistatic-z", "step-y", "step-z", "push-y", "push-z",
                                         "demagnetise-y", "demagnetise-z"], metavar="NAME",
                   help="quasistatic-y|z, step-y|z, push-y|z, demagnetise-y|z (default: all; -o: "
                        "quasistatic-y)")
    c.add_argument("--sample-time", type=float, default=5e-5, metavar="S", help="[s] (default %(default)s)")
    c.add_argument("--amplitude", type=float, default=7.0, metavar="V",
                   help="[V] largest voltage: the range the controller uses (default %(default)s)")
    c.add_argument("--frequency", type=float, default=0.1, metavar="HZ",
                   help="[Hz] of the decaying sine (default %(default)s)")
    c.add_argument("--periods", type=float, default=5.0, metavar="N",
                   help="periods of the decaying sine (default %(default)s)")
    c.add_argument("--hold", type=float, default=1.5, metavar="S",
                   help="[s] each held step (creep) (default %(default)s)")
    c.add_argument("--step", type=float, default=5.0, metavar="V", help="[V] of the step logs (default %(default)s)")
    c.set_defaults(func=cmd_excitation)

    for name, what, kind, scalar in (
            ("export-header", "an observer's constexpr parameters for firmware",
             "header (.h, .hpp, .hh, .hxx), e.g. observer_params.hpp", "float"),
            ("export-fmu", "an FMI 2.0 co-simulation FMU of an observer",
             "FMU (.fmu); its name is the model identifier", "double")):
        x = add(name, help=what)
        x.add_argument("observer", metavar="OBS|MODEL", help="observer file, or model / 'paper' (designed now)")
        x.add_argument("-o", "--output", required=True, metavar="OUT", help=kind)
        x.add_argument("--scalar", default=scalar, choices=["float", "double"],
                       help="scalar type of the observer's parameters (default %(default)s)")
        _design_options(x)
        x.set_defaults(func=cmd_export_header if name == "export-header" else cmd_export_fmu)
    for q in sub.choices.values():
        finish_help(q)
    return p


def _single_threaded_blas() -> None:
    """One BLAS thread unless the user chose otherwise: the tool's matrices are small (20 states), and
    OpenBLAS's idle threads spin on the cores that the estimate pipeline's reader, observer and writer
    threads need. No transparent huge pages for numpy's arrays unless the user chose otherwise: the
    tool allocates many short-lived arrays of a whole log, and on a virtual machine the first touch of
    a huge page can cost far more than the work done in it (identify on the recommended profiles,
    docs/performance.md: the Gamma fits 8 s instead of 11 s on a 2-core VM). Both take effect only
    before numpy is first imported (as when run as ``piezo-uio``)."""
    if "numpy" in sys.modules:
        return
    os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")
    if not any(var in os.environ for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")):
        os.environ["OPENBLAS_NUM_THREADS"] = "1"


def _one_line(msg) -> str:
    """An error message on one line, whatever the file names in it hold (line breaks shown as \\n)."""
    return str(msg).replace("\r", "\\r").replace("\n", "\\n")


def main(argv: Sequence[str] | None = None) -> int:
    _single_threaded_blas()
    parser = _parser()
    args = parser.parse_args(argv)
    args.verbose = getattr(args, "verbose", False)
    args.quiet = getattr(args, "quiet", False)
    if args.verbose and args.quiet:
        parser.error("-v/--verbose and -q/--quiet exclude each other")
    handler = logging.StreamHandler()
    handler.setFormatter(LevelFormatter())
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, handlers=[handler])
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from piezo_uio.pipeline.signals import install

    _ECHO["stream"] = None
    previous = install()  # SIGINT / SIGTERM / SIGHUP: the first one unwinds, the later ones are ignored
    code = 1
    try:
        code = _run(args)
    except KeyboardInterrupt as exc:  # a signal while an error was being reported
        code = _interrupted(exc)
    finally:
        code = _restore(previous, code)
    return code


def _interrupted(exc: BaseException) -> int:
    from piezo_uio.pipeline.signals import exit_code

    code = exit_code(exc)
    print("piezo-uio: interrupted" + (f" (signal {code - 128})" if code != 130 else ""), file=sys.stderr)
    return code


def _restore(previous: dict, code: int) -> int:
    """Put the signal handlers back; a signal that lands meanwhile (after the command's last line) ends
    the tool with its exit code, never with a traceback."""
    from piezo_uio.pipeline.signals import restore

    while True:
        try:
            restore(previous)
            return code
        except KeyboardInterrupt as exc:
            code = _interrupted(exc)


def _run(args) -> int:
    """The command, and its errors as one line on stderr -> the exit code."""
    try:
        return args.func(args)
    except UsageError as exc:
        print(f"piezo-uio: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except PiezoUIOError as exc:
        print(f"piezo-uio: error: {_one_line(exc)}", file=sys.stderr)
        return 1
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"piezo-uio: error: {_one_line(f'{where}{exc.strerror or exc}')}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:  # SIGINT, and SIGTERM / SIGHUP (signals.Interrupted)
        return _interrupted(exc)
    except RecursionError:
        print("piezo-uio: error: input nested too deeply", file=sys.stderr)
        return 1
    except MemoryError:
        print("piezo-uio: error: out of memory", file=sys.stderr)
        return 1
    except Exception as exc:  # a bug, not bad input: still one line (the traceback with -v)
        if args.verbose:
            raise
        print(f"piezo-uio: error: internal error ({type(exc).__name__}: {_one_line(str(exc)[:200])}); run with -v for "
              "the traceback and please report it", file=sys.stderr)
        return 1


def entry() -> None:
    """The process entry (``piezo-uio``, ``python -m piezo_uio``): :func:`main`, then exit with its code."""
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    entry()
