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
import os
import sys
from typing import Sequence

from piezo_uio import __version__
from piezo_uio.errors import PiezoUIOError, UsageError

_LOG = logging.getLogger("piezo_uio")

#: The PNGs that ``identify --report DIR`` writes (identify._figures), checked against the inputs.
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


class _NamingFile:
    """``with _NamingFile(path):`` an error while using the file ``path`` names it: a PiezoUIOError that does
    not yet name it gets it in front; a numerical failure (an overflow, a decomposition that does not
    converge on extreme coefficients) becomes one line naming the file instead of a traceback."""

    def __init__(self, path: str, numeric: bool = False):
        self.path = str(path)
        self._errstate = None
        if numeric:  # a design: an overflow is an error naming the file, not a raw RuntimeWarning
            import numpy as np

            self._errstate = np.errstate(over="raise", invalid="raise", divide="raise")

    def __enter__(self) -> "_NamingFile":
        if self._errstate is not None:
            self._errstate.__enter__()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        import numpy as np

        if self._errstate is not None:
            self._errstate.__exit__(exc_type, exc, tb)
        if exc_type is None or self.path == "paper":
            return
        if isinstance(exc, PiezoUIOError):
            if self.path not in str(exc):
                raise type(exc)(f"{self.path}: {exc}") from None
            return
        if isinstance(exc, (np.linalg.LinAlgError, ArithmeticError, ValueError)):
            raise PiezoUIOError(f"{self.path}: cannot be used numerically ({type(exc).__name__}: "
                                f"{str(exc)[:100]})") from None


def _load_model(spec: str):
    from piezo_uio.model.loader import load_model

    with _NamingFile(spec):
        return load_model(spec)


# ------------------------------------------------------------------------------------------- simulate
def cmd_simulate(args) -> int:
    import numpy as np

    from piezo_uio.files.outputs import output_format
    from piezo_uio.limits import INPUT_LIMIT
    from piezo_uio.logs import LogChunk, read_log, write_npy
    from piezo_uio.logs.table_writer import write_table
    from piezo_uio.runtime.plant import Plant

    fmt = output_format(args.output, "table")
    _check_paths([("MODEL", args.model), ("IN", args.input)], [("-o", args.output)])
    model = _load_model(args.model)
    log = read_log(args.input, columns=args.columns, required=("t", "Uy", "Uz"),
                   expected_ts=model.sample_time)
    U = log.U
    F = log.F if log.F is not None else np.zeros_like(U)
    with _NamingFile(args.model):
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

    if os.path.lexists(args.out) and not os.path.isdir(args.out):
        raise PiezoUIOError(f"--out {args.out}: exists and is not a directory")

    echo = (lambda msg: None) if args.quiet else _echo
    estimation = None
    if not args.no_estimation:
        from piezo_uio.sim.demo_estimation import estimation_demo as estimation
    run_demo(args.out, _load_model("paper"), echo=echo, estimation=estimation)
    if not args.no_estimation and not args.no_end_to_end:
        from piezo_uio.sim.labsim import end_to_end

        echo("End to end on a lab-like plant (not in the model class): calibration logs -> identify -> "
             "design -> estimate")
        e2e = end_to_end(os.path.join(args.out, "end_to_end"), echo=echo)
        echo("wrote: " + ", ".join(os.path.relpath(f, args.out) for f in e2e) + f" in {args.out}")
    return 0


# --------------------------------------------------------------------------------------------- design
def _design_kwargs(args) -> dict:
    kw = {"method": args.method, "noise_rms": args.noise}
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
    with _NamingFile(args.model, numeric=True):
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
            with _NamingFile(spec):
                return load_observer(spec)
    model = _load_model(spec)
    with _NamingFile(spec, numeric=True):
        return design_observer(model, **_design_kwargs(args))


def cmd_estimate(args) -> int:
    from piezo_uio.pipeline.estimate import estimate_logs
    from piezo_uio.pipeline.outputs import ESTIMATE_SUFFIX, SMOOTHED_SUFFIX, check_options, estimate_outputs

    check_options(args.logs, args.output, args.out_dir, args.jobs, args.smooth)
    # every output (generated names included) against every input, before anything is read or written
    outs = estimate_outputs(args.logs, output=args.output, out_dir=args.out_dir, summary=args.summary,
                            plot=args.plot, suffix=SMOOTHED_SUFFIX if args.smooth else ESTIMATE_SUFFIX)
    _check_paths([("OBS", args.observer)] + [("LOG", p) for p in args.logs], outs)
    observer = _load_observer_or_design(args.observer, args)
    estimate_logs(observer, args.logs, output=args.output, out_dir=args.out_dir, summary=args.summary,
                  plot=args.plot, columns=args.columns, jobs=args.jobs, quiet=args.quiet,
                  resample=args.resample, echo=_echo, states=not args.no_states, smooth=args.smooth)
    return 0


# ------------------------------------------------------------------------------------------- identify
def cmd_identify(args) -> int:
    from piezo_uio.files.outputs import output_format
    from piezo_uio.logs.progress import Stages

    output_format(args.output, "json")
    logs = [("--step-y", args.step_y), ("--step-z", args.step_z), ("--sine-y", args.sine_y),
            ("--sine-z", args.sine_z), ("--push-y", args.push_y), ("--push-z", args.push_z)]
    outs = [("-o", args.output)]
    if args.report:
        if os.path.lexists(args.report) and not os.path.isdir(args.report):
            raise PiezoUIOError(f"--report {args.report}: exists and is not a directory")
        outs += [("--report", os.path.join(args.report, f)) for f in REPORT_FIGURES]
    _check_paths(logs, outs)  # (before the fitting code is even imported: a bad path fails at once)
    from piezo_uio.identification.identify import identify_model
    from piezo_uio.identification.report import format_identification_report

    with Stages("identify", quiet=args.quiet) as stages:
        model, report = identify_model(args.step_y, args.step_z, args.sine_y, args.sine_z, args.push_y,
                                       args.push_z, n_hysterons=args.hysterons, order=args.order,
                                       report_dir=args.report, method=args.method, columns=args.columns,
                                       hysteresis=args.hysteresis, stages=stages)
        stages.start("writing the model")
        model.save(args.output)
    for w in report.get("warnings") or ():
        print(f"piezo-uio: warning: {w}", file=sys.stderr)
    if not args.quiet:
        _echo(format_identification_report(report))
        _echo(f"identify: model -> {args.output}" + (f", plots in {args.report}" if args.report else ""))
    return 0


# ----------------------------------------------------------------------------------------- excitation
def cmd_excitation(args) -> int:
    from piezo_uio.identification.excitation import write_profiles

    paths = write_profiles(args.output, profile=args.profile, sample_time=args.sample_time,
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

_VERBOSE_HELP = "notes, e.g. a model's DC normalisation (default: off)"
_QUIET_HELP = "errors and warnings only (default: off)"


def _common_options(q: argparse.ArgumentParser, top: bool) -> None:
    """-v / -q, accepted before the subcommand and after it (``piezo-uio -v estimate ...`` and
    ``piezo-uio estimate ... -v``). On the subcommands the default is SUPPRESS, so that an option given
    before the subcommand is not reset by the subcommand's default."""
    kw = {} if top else {"default": argparse.SUPPRESS}
    q.add_argument("-v", "--verbose", action="store_true", help=_VERBOSE_HELP, **kw)
    q.add_argument("-q", "--quiet", action="store_true", help=_QUIET_HELP, **kw)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="piezo-uio", description="Force and state estimation for 2-DoF "
                                "piezoelectric cantilevers (PI hysteresis + inverse-dynamics UIO).",
                                epilog="'piezo-uio COMMAND --help' for each command's options. MODEL is a "
                                       "model file or 'paper' (the built-in model); OBS an observer file.")
    p.add_argument("--version", action="version", version=f"piezo-uio {__version__}")
    _common_options(p, top=True)
    common = argparse.ArgumentParser(add_help=False)
    _common_options(common, top=False)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    def add(name: str, **kw) -> argparse.ArgumentParser:
        return sub.add_parser(name, parents=[common], **kw)

    d = add("demo", help="the paper's experiments in simulation on the built-in model")
    d.add_argument("--out", default="piezo_uio_demo", help="output folder for the PNG plots (default %(default)s)")
    d.add_argument("--no-estimation", action="store_true",
                   help="calibration experiments only (Figs. 2, 3) (default: force estimation too)")
    d.add_argument("--no-end-to-end", action="store_true",
                   help="skip the end-to-end part (lab-like logs -> identify -> design -> estimate, ~1 min) "
                        "(default: run it)")
    d.set_defaults(func=cmd_demo)

    s = add("simulate", help="plant response to the U (and F) columns of a log")
    s.add_argument("model", help="model file, or 'paper'")
    s.add_argument("input", help="log with columns t, Uy, Uz and optionally Fy, Fz (CSV, .mat, .npy; '-': CSV on stdin)")
    s.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="output log t, Uy, Uz, Fy, Fz, y, z: .csv/.txt/.dat, .npy, .mat or .parquet by extension; "
                        "'-': CSV on stdout")
    s.add_argument("--columns", metavar="MAP", help=_COLUMNS_HELP)
    s.set_defaults(func=cmd_simulate)

    def design_options(q):
        q.add_argument("--method", default="auto", choices=["auto", "uio", "inverse", "kalman"],
                       help="uio: the paper's UIO; inverse: open-loop inverse dynamics; kalman: augmented-state "
                            "Kalman filter; auto: uio if the model is strongly detectable, else kalman "
                            "(default %(default)s)")
        q.add_argument("--bandwidth", type=float, metavar="HZ",
                       help="force bandwidth [Hz] vs noise (default 40, kalman 25)")
        q.add_argument("--noise", type=float, default=0.005, metavar="UM",
                       help="displacement sensor noise RMS [um] (default %(default)s)")
        q.add_argument("--tau-f", type=float, metavar="S",
                       help="paper's Eq. 12 filter constant [s], 5e-5 (default: off)")

    g = add("design", help="design an observer from a model, print its report")
    g.add_argument("model", help="model file, or 'paper'")
    g.add_argument("-o", "--output", required=True, metavar="OUT", help="observer file to write (.json; '-': stdout)")
    design_options(g)
    g.set_defaults(func=cmd_design)

    e = add("estimate", help="estimate forces and states from logs")
    e.add_argument("observer", metavar="OBS|MODEL",
                   help="observer file, or model file / 'paper' (designed now)")
    e.add_argument("logs", nargs="+", metavar="LOG", help="log files (CSV, .mat, .npy; '-': CSV on stdin)")
    e.add_argument("-o", "--output", metavar="OUT", help="output for one log: .csv, .npy, .mat or .parquet by extension, '-': CSV on stdout "
                        "(no default: -o or --out-dir)")
    e.add_argument("--out-dir", metavar="DIR", help="several logs: DIR/<log>.estimate.csv (no default)")
    e.add_argument("--summary", metavar="S.json",
                   help="JSON summary, errors if the log has Fy, Fz (default: none)")
    e.add_argument("--plot", metavar="P.png",
                   help="PNG figure; several logs: P-<log>.png (default: none)")
    e.add_argument("--columns", metavar="MAP", help=_COLUMNS_HELP)
    e.add_argument("--jobs", type=int, default=1, metavar="N", help="logs processed in parallel, at most one per log and CPU (default %(default)s)")
    e.add_argument("--resample", action="store_true",
                   help="resample a log of another Ts (default: refuse it)")
    e.add_argument("--no-states", action="store_true",
                   help="leave out the state columns x1..xn (default: written)")
    e.add_argument("--smooth", action="store_true",
                   help="offline, non-causal estimate (fixed-interval RTS smoother on the Kalman model): "
                        "no lag, same columns (default: causal observer)")
    design_options(e)
    e.set_defaults(func=cmd_estimate)

    i = add("identify", help="identify a model from calibration logs (paper Sections 3.1-3.3)")
    for opt, what in (("--step-y", "5 V step on Uy, Uz = 0"), ("--step-z", "5 V step on Uz, Uy = 0"),
                      ("--sine-y", "quasi-static (0.1 Hz) sine on Uy"), ("--sine-z", "quasi-static sine on Uz"),
                      ("--push-y", "static pushes in y at U = 0, with Fy, Fz"),
                      ("--push-z", "static pushes in z at U = 0, with Fy, Fz")):
        i.add_argument(opt, required=True, metavar="LOG", help=f"log: {what}")
    i.add_argument("-o", "--output", required=True, metavar="OUT", help="model file to write (.json)")
    i.add_argument("--hysterons", type=int, default=None, metavar="N",
                   help="hysterons per PI / asymmetric PI (default: chosen by held-out error)")
    i.add_argument("--hysteresis", default="auto", metavar="CLASSES",
                   help="Gamma classes to choose from by held-out error in mN: 'auto' (pi, api, everett, "
                        "each with and without creep) or a list of pi, api, preisach, everett, each "
                        "optionally +creep (default %(default)s)")
    i.add_argument("--order", type=int, default=None, metavar="N",
                   help="order of each D_ij (default: 3 or 4, the best invertible fit)")
    i.add_argument("--method", default="auto", choices=["auto", "armax", "oe"],
                   help="step-response fit: ARMAX, output-error, or auto: all compared, the best invertible "
                        "fit kept (default %(default)s)")
    i.add_argument("--report", metavar="DIR",
                   help="write Fig. 2- and Fig. 3-style plots, measured vs model (default: none)")
    i.add_argument("--columns", metavar="MAP", help=_COLUMNS_HELP)
    i.set_defaults(func=cmd_identify)

    c = add("excitation", help="write the recommended calibration voltage profiles (CSV, .npy, .mat, .parquet; "
                       "docs/calibration.md)")
    c.add_argument("-o", "--output", required=True, metavar="DIR|FILE",
                   help="a folder (every profile, NAME.csv) or one profile's file by extension: .csv, .npy, "
                        ".mat (the columns and a From Workspace matrix [t Uy Uz] named as the profile), .parquet")
    c.add_argument("--profile", choices=["quasistatic-y", "quasistatic-z", "step-y", "step-z", "push-y", "push-z",
                                         "demagnetise-y", "demagnetise-z"],
                   help="the profile to write (default: all into a folder; quasistatic-y for a .csv)")
    c.add_argument("--sample-time", type=float, default=5e-5, help="sample time [s] (default %(default)s)")
    c.add_argument("--amplitude", type=float, default=7.0,
                   help="[V] largest voltage: cover the range the controller will use (default %(default)s)")
    c.add_argument("--frequency", type=float, default=0.1, help="[Hz] of the decaying sine (default %(default)s)")
    c.add_argument("--periods", type=float, default=5.0, help="periods of the decaying sine (default %(default)s)")
    c.add_argument("--hold", type=float, default=1.5, help="[s] each held step (creep) (default %(default)s)")
    c.add_argument("--step", type=float, default=5.0, help="[V] the step of the step logs (default %(default)s)")
    c.set_defaults(func=cmd_excitation)

    x = add("export-header", help="constexpr parameters of an observer for a firmware build")
    x.add_argument("observer", metavar="OBS|MODEL",
                   help="observer file, or model file / 'paper' (designed now)")
    x.add_argument("-o", "--output", required=True, metavar="OUT", help="header to write (.h, .hpp, .hh, .hxx), e.g. observer_params.hpp")
    x.add_argument("--scalar", default="float", choices=["float", "double"],
                   help="scalar type of the exported parameters (default %(default)s)")
    design_options(x)
    x.set_defaults(func=cmd_export_header)

    f = add("export-fmu", help="an FMI 2.0 co-simulation FMU of an observer (Simulink, dSPACE VEOS, FMI tools)")
    f.add_argument("observer", metavar="OBS|MODEL",
                   help="observer file, or model file / 'paper' (designed now)")
    f.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="FMU to write (.fmu); its name is the model identifier, e.g. observer.fmu")
    f.add_argument("--scalar", default="double", choices=["float", "double"],
                   help="scalar type of the observer inside the FMU (default %(default)s)")
    design_options(f)
    f.set_defaults(func=cmd_export_fmu)
    return p


def _single_threaded_blas() -> None:
    """One BLAS thread unless the user chose otherwise: the tool's matrices are small (20 states), and
    OpenBLAS's idle threads spin on the cores that the estimate pipeline's reader, observer and writer
    threads need. Takes effect only before numpy is first imported (as when run as ``piezo-uio``)."""
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        if var in os.environ:
            return
    if "numpy" not in sys.modules:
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
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="piezo-uio: %(message)s")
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
