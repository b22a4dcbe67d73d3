"""Identification of the 2-DoF piezo model from the six calibration logs (paper Sections 3.1-3.3).

Three experiments, six logs (CSV / .mat / .npy, read with :func:`piezo_uio.logs.read_log`), each
checked for what it claims (:mod:`piezo_uio.identification.checks`):

* **push-y, push-z** -- U = 0 and slow pushes, with the reference force sensor: the compliance s_p
  (:mod:`piezo_uio.identification.compliance`);
* **step-y, step-z** -- a voltage step on one input from rest: D(s), every transfer fitted by ARMAX
  and by output error (:mod:`piezo_uio.identification.steps`), the order and estimator chosen among
  the candidates whose sampled force path is invertible (:mod:`piezo_uio.identification.selection`);
* **quasistatic-y, quasistatic-z** -- a quasi-static excitation on one input: Gamma_ij, every hysteresis class
  fitted through the identified D_ij and chosen by held-out error in mN
  (:mod:`piezo_uio.identification.hysteresis_fit`).

:func:`identify_model` returns the model and the report (:mod:`piezo_uio.identification.report`);
with a report folder it also draws the figures (:mod:`piezo_uio.identification.figures`).
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from typing import Any, Mapping

import numpy as np

from piezo_uio.errors import PiezoUIOError
from piezo_uio.files.jsonfile import json_ready
from piezo_uio.hysteresis.front_end import build_operator
from piezo_uio.hysteresis.initial_state import at_rest_filter
from piezo_uio.identification.checks import LOG_LABELS, LOG_NAMES, check_logs
from piezo_uio.identification.compliance import fit_compliance
from piezo_uio.identification.figures import write_figures
from piezo_uio.identification.hysteresis_fit import dynamics_filter, fit_hysteresis, parse_classes
from piezo_uio.identification.selection import select_dynamics
from piezo_uio.identification.steps import check_method
from piezo_uio.logs.progress import Stages
from piezo_uio.model.hysteresis_params import hysteresis_to_dict
from piezo_uio.model.model import TRANSFERS, Model

__all__ = ["identify_model", "identify_from_chunks"]


def _checked_options(n_hysterons, order, method) -> tuple[int | None, int | None]:
    """(n_hysterons, order) as ints (or None); every option in its range."""
    if n_hysterons is not None:
        n_hysterons = int(n_hysterons)
        if not 1 <= n_hysterons <= 200:
            raise PiezoUIOError(f"--hysterons must be in 1..200, got {n_hysterons}")
    order = None if order is None else int(order)
    if order is not None and not 1 <= order <= 8:
        raise PiezoUIOError(f"--order must be in 1..8, got {order}")
    check_method(method, "--method")
    return n_hysterons, order


def _checked_workers(workers) -> int:
    """The processes for the Gamma fits: ``workers`` (an int >= 1) or, when None, the usable CPUs (<= 4)."""
    if workers is None:
        try:
            cpus = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):  # pragma: no cover - not Linux
            cpus = os.cpu_count() or 1
        return max(1, min(4, cpus))
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise PiezoUIOError(f"identify: workers must be an int >= 1 or None, got {workers!r}")
    return workers


def _require_positive_direct_compliance(S) -> None:
    for i, out in enumerate("yz"):
        if not float(S[i, i]) > 0:
            raise PiezoUIOError(f"identify: the direct compliance s_{out}{out} = {float(S[i, i]):.4g} um/mN is not "
                                "positive: check the sign convention of the force sensor in the push logs")


def _identify_dynamics(report: dict, chunks, checks, Ts: float, S, order, method, pool=None) -> tuple[dict, dict]:
    """D(s) from the steps (:func:`select_dynamics`) -> (dyn {key: (num, den)}, fits {key: fit_step-like
    dict}); fills report "order", "selection", "warnings", "minimum_phase" and "dynamics"."""
    try:
        dyn, fits, selection = select_dynamics(chunks, checks, Ts, S, order=order, method=method, pool=pool)
    except ValueError as exc:
        raise PiezoUIOError(f"identify: {exc}") from None
    chosen = selection["candidates"][selection["chosen"]]
    report["order"] = chosen["order"]
    report["order_requested"] = order
    report["selection"] = selection
    report["warnings"] = list(selection["warnings"])
    report["minimum_phase"] = {"constrained": chosen["constrained"],
                               "strongly_detectable": bool(chosen["invertible"]),
                               "max_invariant_zero_abs": chosen["max_zero_abs"]}
    for ax in "yz":
        amp = checks[f"step_{ax}"]["amplitude_V"]
        for out in "yz":
            key = out + ax
            res = fits[key]
            report["dynamics"][key] = {
                "chosen": res["chosen"].method, "reason": res["reason"],
                "armax": res["armax"].summary(),
                "oe": res["oe"].summary() if res["oe"] is not None else None,
                "step_static_gain_um_per_V": res["chosen"].gain / amp,
            }
    return dyn, fits


def _fit_transfer(job) -> tuple[str, Any, float]:
    """One transfer's Gamma fit (in a worker process or here): (key, HysteresisFit without its
    prediction filter (a closure: the caller puts it back), wall seconds)."""
    key, u, y, Ts, classes, dynamics, compliance, sizes, where = job
    t0 = time.perf_counter()
    pf = fit_hysteresis(u, y, Ts, classes=classes, dynamics=dynamics, compliance=compliance, sizes=sizes,
                        where=where)
    pf.info = {k: v for k, v in pf.info.items() if k != "filter"}
    return key, pf, time.perf_counter() - t0


def _worker_init() -> None:
    """A Gamma-fit worker leaves SIGINT to the command (which ends the workers) and ends on SIGTERM."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)


def _huge_page_switch():
    """numpy's switch of its huge-page advice (``set(enabled) -> previous``; the environment variable
    NUMPY_MADVISE_HUGEPAGE is read at import only), or None on a numpy without it."""
    core = getattr(np, "_core", None) or getattr(np, "core", None)  # (numpy 2 / numpy 1)
    return getattr(getattr(core, "multiarray", None), "_set_madvise_hugepage", None)


@contextlib.contextmanager
def _lean_numpy():
    """For the identification: one BLAS thread (the worker processes share the cores; OpenBLAS's own
    threads oversubscribe them) and no transparent-huge-page advice for numpy's arrays (the first touch
    of a huge page on a VM costs more than the work done in many of identify's whole-log arrays;
    docs/performance.md), restored after; the worker processes forked inside inherit both. The command
    line sets the same before numpy is imported; this is for the Python API (identify_model: 22.7 s
    -> 10.3 s on the recommended profiles on a 2-core VM)."""
    from threadpoolctl import threadpool_limits

    set_huge = _huge_page_switch()
    before = set_huge(False) if set_huge is not None and os.environ.get("NUMPY_MADVISE_HUGEPAGE") != "1" else None
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            yield
    finally:
        if before is not None:
            set_huge(before)


@contextlib.contextmanager
def _worker_pool(workers: int):
    """A process pool of ``workers`` (None when 1) for the step fits and the Gamma fits, its size as
    ``pool.size``; on an error or an interruption the workers end at once, not after their fits."""
    if workers <= 1:
        yield None
        return
    from concurrent.futures import ProcessPoolExecutor

    pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init)
    pool.size = workers
    try:
        yield pool
    except BaseException:
        procs = list(getattr(pool, "_processes", None) or {})
        pool.shutdown(wait=False, cancel_futures=True)
        for pid in procs:
            try:
                os.kill(pid, signal.SIGTERM)
            except OSError:
                pass
        raise
    pool.shutdown(wait=True)


def _fit_transfers(jobs, stages: Stages, pool) -> dict:
    """{key: HysteresisFit} of every job (:func:`_fit_transfer`), in ``pool`` when given (the transfers are
    independent); a stage line as each one ends."""
    out = {}
    stages.end()
    if pool is not None and len(jobs) > 1:
        from concurrent.futures import as_completed

        stages.note(f"Gamma {', '.join(job[0] for job in jobs)} ({min(pool.size, len(jobs))} processes)")
        futures = [pool.submit(_fit_transfer, job) for job in jobs]
        for f in as_completed(futures):
            key, pf, dt = f.result()
            out[key] = pf
            stages.done(f"Gamma {key}: {pf.name} {pf.size}", dt)
    else:
        for job in jobs:
            stages.note(f"Gamma {job[0]}")
            key, pf, dt = _fit_transfer(job)
            out[key] = pf
            stages.done(f"Gamma {key}: {pf.name} {pf.size}", dt)
    return out


def _identify_hysteresis(report: dict, chunks, checks, names, dyn, Ts: float, S, classes,
                         n_hysterons, stages: Stages, pool) -> tuple[dict, dict]:
    """Gamma from the quasi-static logs (:func:`fit_hysteresis`, through the identified D) -> (hyst {key:
    parameters}, pifits {key: (HysteresisFit, u, y)}); fills report "hysteresis_selection" and
    "hysteresis"."""
    hyst, pifits = {}, {}
    sizes = None if n_hysterons is None else {"pi": (n_hysterons,), "api": (n_hysterons,)}
    report["hysteresis_selection"] = {}
    jobs = []
    for j, ax in enumerate("yz"):
        for i, out in enumerate("yz"):
            key = out + ax
            jobs.append((key, chunks[f"sine_{ax}"].U[:, j], chunks[f"sine_{ax}"].delta[:, i], Ts, classes, dyn[key],
                         float(S[i, i]), sizes, f"{names[f'sine_{ax}']}: {key}"))
    fits = _fit_transfers(jobs, stages, pool)
    for key, u, y, *_ in jobs:
        pf = fits[key]
        pf.info["filter"] = at_rest_filter(*dynamics_filter(*dyn[key], Ts))
        amp = checks[f"step_{key[1]}"]["amplitude_V"]
        pifits[key] = (pf, u, y)
        hyst[key] = pf.params
        g_pi = float(build_operator(pf.params, Ts).run(np.array([amp]))[0]) / amp
        report["hysteresis_selection"][key] = pf.table
        report["hysteresis"][key] = {
            "class": pf.name, "size": pf.size, "selection": pf.info["selection"],
            "rms_um": pf.rms, "range_um": pf.range, "rms_pct_range": pf.rms_pct, "offset_um": pf.offset,
            "initial_excursion_V": pf.excursion, "remanent_um": pf.remanent, "started_at_rest": pf.at_rest,
            "sign": pf.sign, "n_hysterons": pf.size, "amplitude_V": float(np.max(np.abs(u))),
            "parameters": hysteresis_to_dict(pf.params),
            "step_gain_from_pi_um_per_V": g_pi,
            "step_gain_measured_um_per_V": report["dynamics"][key]["step_static_gain_um_per_V"],
        }
    return hyst, pifits


def _checked_compliance(compliance) -> np.ndarray:
    """A known compliance s_p (2, 2) [um/mN] (``identify --compliance``): finite, positive direct terms."""
    try:
        S = np.array(compliance, dtype=float)
    except (TypeError, ValueError):
        raise PiezoUIOError(f"identify: the compliance must be 2 x 2 numbers [um/mN], got {compliance!r}") from None
    if S.size == 4:
        S = S.reshape(2, 2)
    if S.shape != (2, 2) or not np.all(np.isfinite(S)):
        raise PiezoUIOError(f"identify: the compliance must be 2 x 2 finite numbers [um/mN], got {compliance!r}")
    _require_positive_direct_compliance(S)
    return S


def _voltage_range(chunks) -> dict:
    """{"Uy": (lo, hi), "Uz": (lo, hi)}: the voltage range the model is calibrated on (every log)."""
    vrange = {}
    for j, name in enumerate(("Uy", "Uz")):
        lo = min(float(np.min(chunks[k].U[:, j])) for k in chunks)
        hi = max(float(np.max(chunks[k].U[:, j])) for k in chunks)
        vrange[name] = (lo, hi)
    return vrange


def identify_from_chunks(chunks: Mapping[str, Any], names: Mapping[str, str] | None = None,
                         n_hysterons: int | None = None, order: int | None = None,
                         method: str = "auto", report_dir=None, hysteresis="auto",
                         compliance=None, stages: Stages | None = None,
                         workers: int | None = None) -> tuple[Model, dict]:
    """:func:`identify_model` on LogChunks already read ({"step_y": chunk, ...}); ``names`` label them."""
    classes = parse_classes(hysteresis)
    stages = Stages(quiet=True) if stages is None else stages
    workers = _checked_workers(workers)
    names = {k: (names or {}).get(k, LOG_LABELS[k] + " log") for k in LOG_NAMES}
    known = None if compliance is None else _checked_compliance(compliance)
    needed = [k for k in LOG_NAMES if known is None or not k.startswith("push")]
    missing = [LOG_LABELS[k] for k in needed if chunks.get(k) is None]
    if missing:
        raise PiezoUIOError(f"identify: missing log(s) {', '.join(missing)}"
                            + (" (or give a known compliance instead of the pushes)" if known is None
                               and all(m.startswith("push") for m in missing) else ""))
    n_hysterons, order = _checked_options(n_hysterons, order, method)
    chunks = {k: v for k, v in chunks.items() if k in LOG_NAMES and v is not None}
    stages.start("checking the logs")
    checks, Ts = check_logs(chunks, names)

    report: dict[str, Any] = {"sample_time": Ts, "order": order, "n_hysterons": n_hysterons,
                              "hysteresis_classes": list(classes),
                              "method": method, "logs": {}, "dynamics": {}, "hysteresis": {},
                              "compliance": {}, "figures": []}
    for k in checks:
        report["logs"][k] = {"file": os.path.basename(str(names[k])),
                             **{a: b for a, b in checks[k].items() if a != "k0"}}
    comp = None
    if "push_y" in chunks and "push_z" in chunks:
        stages.start("compliance from the pushes")
        comp = fit_compliance([(chunks["push_y"].F, chunks["push_y"].delta),
                               (chunks["push_z"].F, chunks["push_z"].delta)], Ts)
    S = comp["compliance"] if known is None else known
    with _lean_numpy(), _worker_pool(workers) as pool:
        stages.start("D(s) from the steps")
        dyn, fits = _identify_dynamics(report, chunks, checks, Ts, S, order, method, pool)
        _require_positive_direct_compliance(S)
        hyst, pifits = _identify_hysteresis(report, chunks, checks, names, dyn, Ts, S, classes, n_hysterons,
                                            stages, pool)
    vrange = _voltage_range(chunks)
    report["voltage_range"] = {k: list(v) for k, v in vrange.items()}
    if known is None:
        report["compliance"] = {"source": "pushes", "value": S.tolist(), "stderr": comp["stderr"].tolist(),
                                "rms_um": comp["rms_um"].tolist(), "n_samples": comp["n_samples"],
                                "offsets_um": comp["offsets"].tolist()}
    else:
        report["compliance"] = {"source": "given", "value": S.tolist()}
        if comp is not None:  # the pushes given too: their fit, for comparison only
            report["compliance"]["pushes"] = comp["compliance"].tolist()

    meta = {"identification": json_ready(report)}
    # built (and so validated) before any figure is drawn
    model = Model.build(Ts, dyn, S, hyst, metadata=meta, name="identified", voltage_range=vrange)
    if report_dir is not None:
        stages.start("figures")
        report["figures"] = write_figures(report_dir, chunks, checks, fits, pifits, comp, Ts,
                                          classes=_chosen_classes(report), order=report["order"])
        meta["identification"]["figures"] = [os.path.basename(f) for f in report["figures"]]
        model = Model.build(Ts, dyn, S, hyst, metadata=meta, name="identified", voltage_range=vrange)
    stages.end()
    return model, report


def _chosen_classes(report) -> str:
    """The Gamma class(es) chosen, in words for a figure's title: "everett+creep", "pi, api"."""
    chosen = []
    for key in TRANSFERS:
        c = report["hysteresis"].get(key, {}).get("class")
        if c and c not in chosen:
            chosen.append(c)
    return ", ".join(chosen)


def identify_model(step_y, step_z, sine_y, sine_z, push_y=None, push_z=None, n_hysterons: int | None = None,
                   order: int | None = None, report_dir=None, method: str = "auto",
                   columns=None, hysteresis="auto", compliance=None, stages: Stages | None = None,
                   workers: int | None = None) -> tuple[Model, dict]:
    """The model from the six calibration logs (paths). Returns (Model, report).

    The report (also stored, JSON-ready, in ``model.metadata["identification"]``) holds per transfer the
    step fit of both estimators and the one chosen, the Gamma fit (class table, RMS in % of range,
    offset, parameters) and the compliance with its standard error; with ``report_dir`` it also lists
    the PNGs written there (Fig. 2-style step responses, Fig. 3-style loops, the push fit). Every log
    problem is a LogError naming the file. ``columns``: a column mapping for the log reader (e.g. "y=disp_y").

    ``order`` None (default) compares the orders 3 and 4; ``method`` "auto" (default) compares ARMAX,
    output error and the per-transfer better of both; the candidate kept is the best fit among those
    whose sampled force path is invertible (:mod:`piezo_uio.identification.selection`; the table of every
    candidate is ``report["selection"]``). ``report["warnings"]`` says when the model written is not
    invertible (and what works) or the chosen fit sits on a bound of its parametrisation.

    ``compliance``: a known s_p (2 x 2 [um/mN], e.g. a datasheet's or a separate calibration's): the push
    logs are then optional (given too, their fit is reported for comparison, not used).
    ``stages``: a :class:`piezo_uio.logs.progress.Stages` that shows each stage as it ends (default:
    nothing shown). ``workers``: processes for the four Gamma fits (default: the CPUs this process may
    use, at most 4; 1 fits them here, one after another: the same results).
    """
    from piezo_uio.logs import read_log

    stages = Stages(quiet=True) if stages is None else stages
    stages.start("reading the logs")
    paths = dict(zip(LOG_NAMES, (step_y, step_z, sine_y, sine_z, push_y, push_z)))
    chunks = {}
    for k, p in paths.items():
        if p is None:
            if compliance is not None and k.startswith("push"):
                continue
            raise PiezoUIOError(f"identify: no {LOG_LABELS[k]} log given"
                                + (" (or a known compliance)" if k.startswith("push") else ""))
        chunks[k] = read_log(p, columns=columns) if columns is not None else read_log(p)
    return identify_from_chunks(chunks, names={k: str(p) for k, p in paths.items() if p is not None},
                                n_hysterons=n_hysterons, order=order, method=method, report_dir=report_dir,
                                hysteresis=hysteresis, compliance=compliance, stages=stages, workers=workers)
