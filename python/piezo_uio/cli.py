"""``piezo-uio``: the command-line tool.

    piezo-uio demo [--out DIR]                      the paper's experiments in simulation (built-in model)
    piezo-uio simulate MODEL IN.csv -o OUT.csv      plant response (y, z) to the U and F columns of IN
    piezo-uio design MODEL -o OBS.json [...]        observer gains and the design report
    piezo-uio estimate OBS|MODEL LOG... -o OUT.csv  force and state estimates
    piezo-uio excitation -o DIR|FILE                the recommended calibration voltage profiles (CSV)

MODEL is a model file or ``paper`` (the built-in model). Errors are one line on stderr, exit code 2 for
bad usage and 1 for bad input; nothing half-written is left behind.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from typing import Sequence

from . import __version__
from .errors import PiezoUIOError

_LOG = logging.getLogger("piezo_uio")


class _Fail(Exception):
    pass


def _echo(msg: str) -> None:
    print(msg, flush=True)


def _load_model(spec: str):
    from .model import load_model

    return load_model(spec)


# ------------------------------------------------------------------------------------------- simulate
def cmd_simulate(args) -> int:
    import numpy as np

    from . import logio
    from .plant import Plant

    model = _load_model(args.model)
    log = logio.read_log(args.input, columns=args.columns, required=("t", "Uy", "Uz"),
                         expected_ts=model.sample_time)
    U = log.U
    F = log.F if log.F is not None else np.zeros_like(U)
    delta = Plant(model).simulate(U, F)
    cols = [log.t, U[:, 0], U[:, 1], F[:, 0], F[:, 1], delta[:, 0], delta[:, 1]]
    logio.write_csv_atomic(args.output, ["t", "Uy", "Uz", "Fy", "Fz", "y", "z"], [np.column_stack(cols)])
    if not args.quiet:
        _echo(f"simulate: {len(log.t)} samples -> {args.output}")
    return 0


# ----------------------------------------------------------------------------------------------- demo
def cmd_demo(args) -> int:
    from .demo import run_demo

    estimation = None
    if not args.no_estimation:
        try:
            from .demo_estimation import estimation_demo as estimation
        except ImportError:  # the observer part is optional while it is being built
            estimation = None
    files = run_demo(args.out, _load_model("paper"), echo=_echo, estimation=estimation)
    if not args.no_estimation and not args.no_end_to_end:
        from .labsim import end_to_end

        _echo("End to end on a lab-like plant (not in the model class): calibration logs -> identify -> "
              "design -> estimate")
        e2e = end_to_end(os.path.join(args.out, "end_to_end"), echo=_echo)
        _echo("wrote: " + ", ".join(os.path.relpath(f, args.out) for f in e2e) + f" in {args.out}")
        files += e2e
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
    from .design import design_observer, format_report

    model = _load_model(args.model)
    obs = design_observer(model, **_design_kwargs(args))
    obs.save(args.output)
    if not args.quiet:
        _echo(format_report(obs.report))
        _echo(f"design: {obs.method} observer -> {args.output}")
    return 0


# ------------------------------------------------------------------------------------------- estimate
def _load_observer_or_design(spec: str, args):
    from .design import design_observer, load_observer

    if spec != "paper" and os.path.isfile(spec):
        import json

        try:
            with open(spec, encoding="utf-8") as f:
                head = json.load(f)
        except (OSError, ValueError) as exc:
            raise PiezoUIOError(f"{spec}: cannot read as JSON: {exc}") from None
        if isinstance(head, dict) and head.get("format") == "piezo_uio.observer":
            return load_observer(spec)
    model = _load_model(spec)
    return design_observer(model, **_design_kwargs(args))


def cmd_estimate(args) -> int:
    from .estimate import estimate_logs

    if len(args.logs) > 1 and args.output:
        raise _Fail("estimate: several logs need --out-dir DIR, not -o")
    if not args.output and not args.out_dir:
        raise _Fail("estimate: give -o OUT.csv (one log) or --out-dir DIR")
    observer = _load_observer_or_design(args.observer, args)
    estimate_logs(observer, args.logs, output=args.output, out_dir=args.out_dir, summary=args.summary,
                  plot=args.plot, columns=args.columns, jobs=args.jobs, quiet=args.quiet,
                  resample=args.resample, echo=_echo, states=not args.no_states)
    return 0


# ------------------------------------------------------------------------------------------- identify
def cmd_identify(args) -> int:
    from .identify import format_identification_report, identify_model

    model, report = identify_model(args.step_y, args.step_z, args.sine_y, args.sine_z, args.push_y, args.push_z,
                                   n_hysterons=args.hysterons, order=args.order, report_dir=args.report,
                                   method=args.method, columns=args.columns, hysteresis=args.hysteresis)
    model.save(args.output)
    if not args.quiet:
        _echo(format_identification_report(report))
        _echo(f"identify: model -> {args.output}" + (f", plots in {args.report}" if args.report else ""))
    return 0


# ----------------------------------------------------------------------------------------- excitation
def cmd_excitation(args) -> int:
    from .excitation import write_profiles

    paths = write_profiles(args.output, profile=args.profile, sample_time=args.sample_time,
                           amplitude=args.amplitude, frequency=args.frequency, periods=args.periods,
                           hold=args.hold, step=args.step)
    if not args.quiet:
        _echo("excitation: " + ", ".join(paths))
    return 0


# -------------------------------------------------------------------------------------- export-header
def cmd_export_header(args) -> int:
    from .design import load_observer
    from .export import export_header

    export_header(load_observer(args.observer), args.output, scalar=args.scalar)
    if not args.quiet:
        _echo(f"export-header: {args.scalar} parameters -> {args.output}")
    return 0


# ----------------------------------------------------------------------------------------------- main
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="piezo-uio", description="Force and state estimation for 2-DoF "
                                "piezoelectric cantilevers (PI hysteresis + inverse-dynamics UIO).")
    p.add_argument("--version", action="version", version=f"piezo-uio {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="log details (normalisation notes, ...)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    d = sub.add_parser("demo", help="the paper's experiments in simulation on the built-in model")
    d.add_argument("--out", default="piezo_uio_demo", help="output folder for the PNG plots (default %(default)s)")
    d.add_argument("--no-estimation", action="store_true", help="calibration experiments only")
    d.add_argument("--no-end-to-end", action="store_true",
                   help="skip the end-to-end part (lab-like logs -> identify -> design -> estimate, ~1 min)")
    d.set_defaults(func=cmd_demo)

    s = sub.add_parser("simulate", help="plant response to the U (and F) columns of a CSV")
    s.add_argument("model", help="model file, or 'paper'")
    s.add_argument("input", help="CSV with columns t, Uy, Uz and optionally Fy, Fz")
    s.add_argument("-o", "--output", required=True, help="output CSV: t, Uy, Uz, Fy, Fz, y, z")
    s.add_argument("--columns", help="column mapping, e.g. Uy=V1,Uz=V2")
    s.add_argument("-q", "--quiet", action="store_true")
    s.set_defaults(func=cmd_simulate)

    def design_options(q):
        q.add_argument("--method", default="uio", choices=["uio", "inverse", "kalman"],
                       help="uio: the paper's inverse-dynamics UIO; inverse: open-loop inverse dynamics; "
                            "kalman: augmented-state Kalman filter (default %(default)s)")
        q.add_argument("--bandwidth", type=float, help="force bandwidth [Hz]: the bandwidth / noise trade-off")
        q.add_argument("--noise", type=float, default=0.005, help="displacement sensor noise RMS [um] "
                       "(default %(default)s)")
        q.add_argument("--tau-f", type=float, help="the paper's filter time constant [s] (e.g. 5e-5 = Ts)")

    g = sub.add_parser("design", help="design an observer from a model")
    g.add_argument("model", help="model file, or 'paper'")
    g.add_argument("-o", "--output", required=True, help="observer file (JSON)")
    design_options(g)
    g.add_argument("-q", "--quiet", action="store_true")
    g.set_defaults(func=cmd_design)

    e = sub.add_parser("estimate", help="estimate forces and states from logs")
    e.add_argument("observer", help="observer file, or a model file / 'paper' (designed with the defaults)")
    e.add_argument("logs", nargs="+", help="log files (CSV, .mat, .npy)")
    e.add_argument("-o", "--output", help="output CSV (one log); a name ending in .npy writes binary")
    e.add_argument("--out-dir", help="output folder (several logs): one CSV per log")
    e.add_argument("--summary", help="summary JSON (per-axis errors when the log has Fy, Fz)")
    e.add_argument("--plot", help="PNG of the estimates (and the reference force) and displacements")
    e.add_argument("--columns", help="column mapping, e.g. y=disp_y,Uy=V1")
    e.add_argument("--jobs", type=int, default=1, help="logs processed in parallel")
    e.add_argument("--resample", action="store_true", help="resample a log whose Ts differs from the observer's")
    e.add_argument("--no-states", action="store_true", help="leave the state columns x1..xn out of the output")
    e.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no summary lines")
    design_options(e)
    e.set_defaults(func=cmd_estimate)

    i = sub.add_parser("identify", help="identify a model from calibration logs (paper Sections 3.1-3.3)")
    for opt, what in (("--step-y", "5 V step on Uy, Uz = 0"), ("--step-z", "5 V step on Uz, Uy = 0"),
                      ("--sine-y", "quasi-static (0.1 Hz) sine on Uy"), ("--sine-z", "quasi-static sine on Uz"),
                      ("--push-y", "static pushes in y at U = 0, with Fy, Fz"),
                      ("--push-z", "static pushes in z at U = 0, with Fy, Fz")):
        i.add_argument(opt, required=True, metavar="LOG", help=f"log: {what}")
    i.add_argument("-o", "--output", required=True, help="model file to write (JSON)")
    i.add_argument("--hysterons", type=int, default=None,
                   help="hysterons per PI / asymmetric PI (default: chosen by held-out error among 10, 15, 20)")
    i.add_argument("--hysteresis", default="auto", metavar="CLASSES",
                   help="Gamma classes to fit and choose from by held-out error in mN: 'auto' (all) or a comma "
                        "list of pi, api, preisach, each optionally +creep (KIND+* for both) "
                        "(default %(default)s)")
    i.add_argument("--order", type=int, default=3, help="order of each D_ij (default %(default)s)")
    i.add_argument("--method", default="auto", choices=["auto", "armax", "oe"],
                   help="step-response fit: ARMAX, output-error, or the better of both (default %(default)s)")
    i.add_argument("--report", metavar="DIR", help="write Fig. 2- and Fig. 3-style plots (measured vs model)")
    i.add_argument("--columns", help="column mapping, e.g. y=disp_y,Uy=V1")
    i.add_argument("-q", "--quiet", action="store_true")
    i.set_defaults(func=cmd_identify)

    c = sub.add_parser("excitation", help="write the recommended calibration voltage profiles as CSV "
                       "(docs/calibration.md)")
    c.add_argument("-o", "--output", required=True, metavar="DIR|FILE",
                   help="a folder (every profile, NAME.csv) or a file ending in .csv (one profile)")
    c.add_argument("--profile", choices=["quasistatic-y", "quasistatic-z", "step-y", "step-z", "push-y", "push-z"],
                   help="the profile to write (default: all into a folder; quasistatic-y for a .csv)")
    c.add_argument("--sample-time", type=float, default=5e-5, help="[s] (default %(default)s)")
    c.add_argument("--amplitude", type=float, default=7.0,
                   help="[V] largest voltage: cover the range the controller will use (default %(default)s)")
    c.add_argument("--frequency", type=float, default=0.1, help="[Hz] of the decaying sine (default %(default)s)")
    c.add_argument("--periods", type=float, default=5.0, help="periods of the decaying sine (default %(default)s)")
    c.add_argument("--hold", type=float, default=1.5, help="[s] each held step (creep) (default %(default)s)")
    c.add_argument("--step", type=float, default=5.0, help="[V] the step of the step logs (default %(default)s)")
    c.add_argument("-q", "--quiet", action="store_true")
    c.set_defaults(func=cmd_excitation)

    x = sub.add_parser("export-header", help="constexpr parameters of an observer for a firmware build")
    x.add_argument("observer", help="observer file (from piezo-uio design)")
    x.add_argument("-o", "--output", required=True, help="header to write, e.g. observer_params.hpp")
    x.add_argument("--scalar", default="float", choices=["float", "double"], help="(default %(default)s)")
    x.add_argument("-q", "--quiet", action="store_true")
    x.set_defaults(func=cmd_export_header)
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


def main(argv: Sequence[str] | None = None) -> int:
    _single_threaded_blas()
    parser = _parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="piezo-uio: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except _Fail as exc:
        print(f"piezo-uio: error: {exc}", file=sys.stderr)
        return 2
    except PiezoUIOError as exc:
        print(f"piezo-uio: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"piezo-uio: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("piezo-uio: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
