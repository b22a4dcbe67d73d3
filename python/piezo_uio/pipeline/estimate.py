"""Run a designed observer over lab logs: streaming, many logs in parallel.

:func:`estimate_log` streams one log (CSV, .mat, .npy; see :mod:`piezo_uio.logs`) through the C++
observer in chunks (memory bounded by the chunk size, whatever the log's length), writes the estimate CSV
(``t, Fy_hat, Fz_hat, y_hat, z_hat, x1..xn, valid``) atomically, and returns a summary
(:mod:`piezo_uio.pipeline.summary`): samples, invalid samples, duration, and per-axis max / RMS error when
the log has reference forces Fy, Fz. :func:`estimate_logs` runs one log, or many (``--jobs``:
:mod:`piezo_uio.pipeline.pool`), with the outputs of :mod:`piezo_uio.pipeline.outputs`.
"""

from __future__ import annotations

import os
from typing import Callable, Sequence

import numpy as np

from piezo_uio.errors import LogError, PiezoUIOError
from piezo_uio.files.outputs import check_paths
from piezo_uio.logs import BufferPool, EstimateWriter, open_log, progress
from piezo_uio.pipeline.outputs import (
    ESTIMATE_SUFFIX,
    SMOOTHED_SUFFIX,
    check_options,
    estimate_outputs,
    log_name,
    out_dir_output,
    output_stems,
    plot_path_for,
)
from piezo_uio.pipeline.pool import run_in_workers, run_job, usable_cpus
from piezo_uio.pipeline.smooth import smooth_log
from piezo_uio.pipeline.stages import OrderedWriter, ReadAhead
from piezo_uio.pipeline.summary import LogTally, echo_warnings, new_outputs, reader_options, summary_line, write_summary

__all__ = ["estimate_log", "estimate_logs"]


def estimate_log(observer, log_path: str, output: str, summary: str | None = None, plot: str | None = None,
                 columns: str | None = None, quiet: bool = False, resample: bool = False,
                 chunk_size: int = 65_536, echo: Callable[[str], None] | None = None,
                 states: bool = True, initial_state: str = "estimate", initial_force=None) -> dict:
    """Estimate forces and states over one log; returns the summary dict (also written to ``summary``).

    ``initial_state``: "estimate" (default) starts the observer from the hysteresis memory state that
    explains the log's first samples, assumed at rest with no contact
    (:meth:`~piezo_uio.runtime.plant.Estimator.start`; the summary's ``initial_state`` reports it, a
    start it cannot explain is a warning); "demagnetised" starts from zero. ``initial_force`` (2,)
    [mN]: a known contact force at the start instead of no contact ("estimate" only).

    ``output`` ending in ``.npy`` writes the binary format (same columns); ``states=False`` leaves the
    state columns x1..xn out (they dominate the cost of writing CSV)."""
    from piezo_uio.runtime.plant import Estimator

    est = Estimator(observer)
    fresh = new_outputs(output, plot, summary)
    model = est.model if est.model is not None else observer.model
    with open_log(log_path, columns=columns, expected_ts=observer.Ts, resample=resample,
                  chunk_size=chunk_size, **reader_options(model)) as reader:
        info = reader.info
        tally = LogTally(model, info.has_force, bool(plot), info.n_samples or info.n_samples_estimate)
        acc, buf = tally.errors, tally.plot
        # No comment line: the header is the first line, as plain CSV readers (numpy, spreadsheets) expect.
        # Three stages overlap: the reader (the CSV parsers run without the GIL) runs ahead in a thread, the
        # observer runs here (C++, GIL released), the writer formats and writes in another thread (C++
        # formatter, GIL released); the order of the output and of the errors is the sequential one.
        with EstimateWriter(output, est.nx if states else 0) as writer, \
                progress(info.n_samples or info.n_samples_estimate, log_name(log_path), quiet) as bar, \
                ReadAhead(reader.iter_chunks()) as chunks, OrderedWriter() as out:
            # output rows and status flags in reused buffers (a buffer is reused once the writer is done
            # with it and no view of it is left); the error sums are accumulated by run_rows, per chunk
            row_pool = BufferPool(len(writer.columns))
            status_pool = BufferPool(0, np.uint8)
            err_sums = np.zeros(6)
            in_place = writer.in_place
            found, first = None, True
            for chunk in chunks:
                n = len(chunk)
                if first:
                    found, first = est.start(chunk.U, chunk.delta, initial_state, initial_force=initial_force), False
                if not in_place:
                    rows, status = est.run_rows(chunk.t, chunk.U, chunk.delta, with_state=states,
                                                out=row_pool.get(n, chunk_size),
                                                status=status_pool.get(n, chunk_size),
                                                F=chunk.F if acc is not None else None, errors=err_sums)
                    tally.add(chunk.U, status)
                    if acc is not None:  # (per chunk: a sum of squares that overflows is summed again, scaled)
                        acc.absorb(err_sums, chunk.F, rows[:, 1:3], status == 0)
                        err_sums[:] = 0.0
                    status = None
                    out.submit(writer.write_rows, rows)
                    if buf is not None:
                        buf.add(chunk.t, rows[:, 1:3], chunk.delta, rows[:, 3:5], chunk.F)
                    bar.update(n)
                    continue
                # binary output: the rows are computed straight into the output's staging buffers (no
                # copy, no writer thread), in as many parts as the buffers' room asks
                done = 0
                while done < n:
                    room = writer.rows_room(n - done)
                    m = room.shape[0]
                    part = slice(done, done + m)
                    F = chunk.F[part] if chunk.F is not None else None
                    rows, st = est.run_rows(chunk.t[part], chunk.U[part], chunk.delta[part], with_state=states,
                                            out=room, status=status_pool.get(m, chunk_size),
                                            F=F if acc is not None else None, errors=err_sums)
                    tally.add(chunk.U[part], st)
                    if acc is not None:
                        acc.absorb(err_sums, F, rows[:, 1:3], st == 0)
                        err_sums[:] = 0.0
                    st = None
                    if buf is not None:
                        buf.add(chunk.t[part], rows[:, 1:3], chunk.delta[part], rows[:, 3:5], F)
                    rows = room = None  # (the views of the buffer go before it is handed on)
                    writer.commit_rows(m)
                    done += m
                bar.update(n)
        start_warning = [found.warning] if found is not None and found.warning else []
        result = tally.summary(log_path, output, observer.method, reader.stats, info.sample_time,
                               list(reader.warnings) + start_warning)
        if found is not None:
            result["initial_state"] = found.summary()
    tally.finish(result, log_path, output, summary, plot, observer.method, echo, quiet, fresh=fresh)
    return result


def estimate_logs(observer, logs: Sequence[str], output: str | None = None, out_dir: str | None = None,
                  summary: str | None = None, plot: str | None = None, columns: str | None = None,
                  jobs: int = 1, quiet: bool = False, resample: bool = False,
                  echo: Callable[[str], None] | None = None, states: bool = True,
                  smooth: bool = False, initial_state: str = "estimate", initial_force=None,
                  out_format: str | None = None) -> list[dict]:
    """One log to ``output``, or many logs to ``out_dir/<name>.estimate.csv`` (``jobs`` in parallel;
    ``out_format``: .npy, .mat, .parquet or the log's own format instead,
    :func:`~piezo_uio.pipeline.outputs.out_dir_format`).

    With several logs, a log that fails is reported and the others go on; the call then raises a
    LogError naming every failed log (after the others are written). Every log prints the same console
    line (:func:`~piezo_uio.pipeline.summary.summary_line`), whatever ``jobs``; ``plot`` with several logs
    writes one figure per log (:func:`~piezo_uio.pipeline.outputs.plot_path_for`). ``smooth``: the offline
    smoother (:func:`piezo_uio.pipeline.smooth.smooth_log`, one job at a time) instead of the causal
    observer, to ``out_dir/<name>.smoothed.csv``. The options are checked by
    :func:`~piezo_uio.pipeline.outputs.check_options` (a UsageError).

    ``summary`` (JSON): one log -> one object; several logs -> a list of them, in the order of ``logs``.
    The object: ``log``, ``output`` (file names), ``method``, ``samples``, ``invalid_samples``,
    ``duration_s``, ``sample_time_s``, ``warnings`` (list of strings) and, when the log has Fy, Fz,
    ``errors``: ``{"Fy": {"max_error_mN", "rms_error_mN", "samples"}, "Fz": {...}}``; a smoothed log has
    ``smoothed`` and ``smoother`` after ``method``; an estimate (smoothed too) has ``initial_state`` (the state it
    started from, see :func:`estimate_log`). A log that failed (several logs only) is
    ``{"log", "error"}``. ``initial_state``: "estimate" or "demagnetised"; ``initial_force`` (2,) [mN]: a
    known contact force at the start (with "estimate"; :func:`estimate_log`)."""
    if initial_state not in ("estimate", "demagnetised"):
        raise PiezoUIOError(f"estimate: initial_state must be 'estimate' or 'demagnetised', got {initial_state!r}")
    if initial_force is not None:
        f = np.asarray(initial_force, float)
        if f.shape != (2,) or not np.all(np.isfinite(f)):
            raise PiezoUIOError(f"estimate: initial_force must be two finite values FY, FZ [mN], got {initial_force!r}")
        if initial_state != "estimate":
            raise PiezoUIOError("estimate: a known initial force needs the initial state 'estimate'")
        initial_force = [float(x) for x in f]
    logs = [os.fspath(p) for p in logs]
    check_options(logs, output, out_dir, jobs, smooth, out_format)
    suffix = SMOOTHED_SUFFIX if smooth else ESTIMATE_SUFFIX
    run_log = smooth_log if smooth else estimate_log
    # no output may be an input or another output (the same file, not just the same name)
    check_paths([("LOG", p) for p in logs], estimate_outputs(logs, output, out_dir, summary, plot, suffix, out_format))
    if output is not None:
        res = run_log(observer, logs[0], output, summary=summary, plot=plot, columns=columns, quiet=quiet,
                      resample=resample, echo=echo, states=states, initial_state=initial_state,
                      initial_force=initial_force)
        return [res]
    names = output_stems(logs)
    if len(set(names)) != len(names):
        raise PiezoUIOError("estimate: two logs have the same file name; their outputs would collide in --out-dir")
    cap = min(jobs, len(logs), usable_cpus())
    if cap < jobs and echo is not None and not quiet:
        echo(f"note: --jobs {jobs} capped at {cap} (at most one worker per log and per CPU)")
    jobs = cap
    created = not os.path.isdir(out_dir)
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as exc:
        raise PiezoUIOError(f"--out-dir {out_dir}: cannot create: {exc.strerror or exc}") from None
    kw = {"columns": columns, "quiet": quiet or jobs > 1, "resample": resample, "states": states,
          "initial_state": initial_state, "initial_force": initial_force}
    job_list = []
    for log, name in zip(logs, names):
        per = dict(kw, plot=plot_path_for(plot, name) if plot else None, echo=echo if jobs == 1 else None)
        job_list.append((run_log, observer, log, out_dir_output(out_dir, log, suffix, out_format), per))
    if jobs == 1:
        results = [run_job(j) for j in job_list]
    else:
        results = run_in_workers(job_list, jobs)
    failed = [r for r in results if "error" in r]
    if echo is not None:
        for r in results:
            if "error" in r:
                echo(f"failed: {r['error']}")
            elif jobs > 1:
                echo_warnings(r, r["log"], echo, quiet)
                if not quiet:
                    echo(summary_line(r, os.path.join(out_dir, r["output"])))
    if failed and len(failed) == len(results) and created:
        try:  # every log failed: the folder this command created goes too (only when empty: nothing else is touched)
            os.rmdir(out_dir)
        except OSError:
            pass
    if summary:
        write_summary(summary, results)
    if failed:
        raise LogError(f"{len(failed)} of {len(logs)} logs failed: " + "; ".join(r["error"] for r in failed))
    return results
