"""Run a designed observer over lab logs: streaming, summaries, plots, many logs in parallel.

:func:`estimate_log` streams one log (CSV, .mat, .npy; see :mod:`piezo_uio.logs`) through the C++
observer in chunks (memory bounded by the chunk size, whatever the log's length), writes the estimate CSV
(``t, Fy_hat, Fz_hat, y_hat, z_hat, x1..xn, valid``) atomically, and returns a summary: samples, invalid
samples, duration, and per-axis max / RMS error when the log has reference forces Fy, Fz.
"""

from __future__ import annotations

import json
import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from piezo_uio.errors import LogError, PiezoUIOError
from piezo_uio.limits import INPUT_LIMIT
from piezo_uio.logs import AtomicWriter, BufferPool, EstimateWriter, open_log, progress

__all__ = ["estimate_log", "estimate_logs", "estimate_outputs", "ErrorAccumulator", "VoltageRange"]

PLOT_POINTS = 20_000  #: at most this many points per curve in --plot (min/max decimation beyond)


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


def _calibrated_range(est):
    """The voltage range the estimator's model was calibrated on ({"Uy": (lo, hi), "Uz": ...}) or None:
    from the Model when the estimator has one, else from the observer file's model section."""
    rng = getattr(est.model, "voltage_range", None)
    if rng is None:
        raw = est.observer.model.get("voltage_range") if isinstance(est.observer.model, dict) else None
        if isinstance(raw, dict) and all(k in raw for k in ("Uy", "Uz")):
            rng = {k: (float(raw[k][0]), float(raw[k][1])) for k in ("Uy", "Uz")}
    return rng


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


class _PlotBuffer:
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


def estimate_log(observer, log_path: str, output: str, summary: str | None = None, plot: str | None = None,
                 columns: str | None = None, quiet: bool = False, resample: bool = False,
                 chunk_size: int = 65_536, echo: Callable[[str], None] | None = None,
                 states: bool = True) -> dict:
    """Estimate forces and states over one log; returns the summary dict (also written to ``summary``).

    ``output`` ending in ``.npy`` writes the binary format (same columns); ``states=False`` leaves the
    state columns x1..xn out (they dominate the cost of writing CSV)."""
    from piezo_uio.runtime.plant import Estimator

    est = Estimator(observer)
    with open_log(log_path, columns=columns, expected_ts=observer.Ts, resample=resample,
                  chunk_size=chunk_size) as reader:
        info = reader.info
        acc = ErrorAccumulator() if info.has_force else None
        buf = _PlotBuffer(info.n_samples or info.n_samples_estimate) if plot else None
        # No comment line: the header is the first line, as plain CSV readers (numpy, spreadsheets) expect.
        # Three stages overlap: the reader (the CSV parsers run without the GIL) runs ahead in a thread, the
        # observer runs here (C++, GIL released), the writer formats and writes in another thread (C++
        # formatter, GIL released); the order of the output and of the errors is the sequential one.
        with EstimateWriter(output, est.nx if states else 0) as writer, \
                progress(info.n_samples or info.n_samples_estimate, _log_name(log_path), quiet) as bar, \
                _Ahead(reader.iter_chunks()) as chunks, _OrderedWriter() as out:
            # output rows and status flags in reused buffers (a buffer is reused once the writer is done
            # with it and no view of it is left); the error sums are accumulated by run_rows
            row_pool = BufferPool(len(writer.columns))
            status_pool = BufferPool(0, np.uint8)
            err_sums = np.zeros(6)
            n_flagged = 0  # samples the observer did not take as measured (status != 0): the invalid ones
            in_place = writer.in_place
            vrange = VoltageRange(_calibrated_range(est))
            for chunk in chunks:
                n = len(chunk)
                vrange.add(chunk.U)
                if not in_place:
                    rows, _ = est.run_rows(chunk.t, chunk.U, chunk.delta, with_state=states,
                                           out=row_pool.get(n, chunk_size), status=status_pool.get(n, chunk_size),
                                           F=chunk.F if acc is not None else None, errors=err_sums)
                    n_flagged += int(np.count_nonzero(_))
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
                    n_flagged += int(np.count_nonzero(st))
                    st = None
                    if buf is not None:
                        buf.add(chunk.t[part], rows[:, 1:3], chunk.delta[part], rows[:, 3:5], F)
                    rows = room = None  # (the views of the buffer go before it is handed on)
                    writer.commit_rows(m)
                    done += m
                bar.update(n)
        if acc is not None:
            acc.absorb(err_sums)
        stats = reader.stats
        warnings = list(reader.warnings) + vrange.warnings()
    if n_flagged > stats.n_invalid:
        # finite but beyond the observer's input bound, or an update that would overflow: invalid too
        warnings.append(f"{n_flagged - stats.n_invalid} finite sample(s) treated as invalid: |U| or |y|, |z| "
                        f"beyond {INPUT_LIMIT:g} (V, um), or an update that would overflow")
    result = {
        "log": _log_name(log_path),
        "output": "stdout" if output == "-" else os.path.basename(output),
        "method": observer.method,
        "samples": int(stats.n_samples),
        "invalid_samples": int(max(n_flagged, stats.n_invalid)),
        "duration_s": float(stats.duration),
        "sample_time_s": float(info.sample_time),
        "warnings": warnings,
    }
    if acc is not None:
        result["errors"] = acc.result()
    if plot:
        from piezo_uio.plots import save_estimate_plot

        t, F_hat, delta, delta_hat, F = buf.arrays()
        save_estimate_plot(plot, t, F_hat, delta, delta_hat, F, title=f"{_log_name(log_path)}: {observer.method}")
    if summary:
        _write_json_atomic(summary, result)
    if echo is not None and not quiet:
        for w in warnings:
            echo(f"warning: {log_path}: {w}")
        echo(summary_line(result, output))
    return result


def summary_line(result: dict, output: str | None = None, note: str = "") -> str:
    """The console line of one estimated log (the same for one log and for many, whatever --jobs):
    ``LOG: N samples, K invalid[, NOTE][; Fy error max A mN, RMS B mN; Fz ...] -> OUTPUT``."""
    line = f"{result['log']}: {result['samples']} samples, {result['invalid_samples']} invalid"
    if note:
        line += f", {note}"
    for ax, e in result.get("errors", {}).items():
        line += f"; {ax} error max {e['max_error_mN']:.4f} mN, RMS {e['rms_error_mN']:.4f} mN"
    return line + f" -> {output if output is not None else result['output']}"


def plot_path_for(plot: str, log_name: str) -> str:
    """``--plot P.png`` with several logs: one figure per log, ``P-<log>.png`` next to P."""
    root, ext = os.path.splitext(plot)
    return f"{root}-{log_name}{ext or '.png'}"


class _Ahead:
    """Iterates ``it`` in a background thread, at most ``depth`` items ahead; items and the exception
    that ends ``it`` come out in order. Closing (the with block's end) stops the thread and closes ``it``."""

    _END = object()

    def __init__(self, it, depth: int = 2):
        import queue
        import threading

        self._it = it
        self._q: "queue.Queue" = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="piezo_uio-reader", daemon=True)
        self._thread.start()

    def _put(self, item) -> bool:
        import queue

        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _run(self) -> None:
        try:
            for item in self._it:
                if not self._put((True, item)):
                    return
            self._put((True, self._END))
        except BaseException as exc:  # handed to the consumer, raised there
            self._put((False, exc))
        finally:
            close = getattr(self._it, "close", None)
            if close is not None:
                close()

    def __iter__(self):
        from piezo_uio.pipeline.signals import queue_get

        while True:
            ok, item = queue_get(self._q)
            if not ok:
                raise item
            if item is self._END:
                return
            yield item

    def __enter__(self) -> "_Ahead":
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self._stop.set()
        if exc_type is not None and issubclass(exc_type, KeyboardInterrupt):
            # interrupted (Ctrl-C, SIGTERM, SIGHUP): the reader may be blocked in a read that never returns
            # (a pipe, a stalled network file); give it a moment, then leave it (a daemon thread) so that
            # the outputs are cleaned up and the process can end
            self._thread.join(timeout=1.0)
            return
        self._thread.join()


class _OrderedWriter:
    """Runs the submitted writes in order in one background thread, at most ``depth`` pending; the first
    failure is raised by the next submit or at the end of the with block (before the file is closed)."""

    def __init__(self, depth: int = 2):
        from concurrent.futures import ThreadPoolExecutor

        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="piezo_uio-writer")
        self._pending: list = []
        self._depth = depth

    def submit(self, fn, *args) -> None:
        from piezo_uio.pipeline.signals import future_result

        while len(self._pending) >= self._depth:
            future_result(self._pending.pop(0))
        self._pending.append(self._pool.submit(fn, *args))

    def __enter__(self) -> "_OrderedWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        from piezo_uio.pipeline.signals import future_result

        try:
            if exc_type is None:
                while self._pending:
                    future_result(self._pending.pop(0))
        finally:
            for f in self._pending:
                f.cancel()
            self._pool.shutdown(wait=True)


def _finite_json(obj):
    """A copy of ``obj`` in which every non-finite float is None (JSON null): the summary stays JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_json(v) for v in obj]
    return obj


def _write_json_atomic(path: str, data) -> None:
    text = json.dumps(_finite_json(data), indent=2, allow_nan=False)
    with AtomicWriter(path, "w") as f:
        f.write(text)
        f.write("\n")


#: a --jobs worker is running a job (read by its signal handler, _worker_signal)
_BUSY = False


def _worker_signal(signum, _frame) -> None:
    """A --jobs worker's SIGINT / SIGTERM / SIGHUP: in a job, the interruption is raised (the job's
    outputs are cleaned up, then _one ends the worker); between jobs there is nothing to clean up and
    the worker ends at once (an interruption raised in the pool's own loop would print its traceback)."""
    from piezo_uio.pipeline.signals import ignore_all, raise_for

    ignore_all()
    if not _BUSY:
        os._exit(128 + signum)
    raise_for(signum)


def _worker_init() -> None:
    """In a --jobs worker: SIGINT, SIGTERM and SIGHUP go through :func:`_worker_signal`."""
    from piezo_uio.pipeline.signals import install

    install(_worker_signal)


def _one(job):
    from piezo_uio.pipeline.signals import Interrupted

    global _BUSY
    observer, log, out, kw = job
    _BUSY = True
    try:
        return estimate_log(observer, log, out, **kw)
    except PiezoUIOError as exc:
        return {"log": _log_name(log), "error": str(exc)}
    except KeyboardInterrupt as exc:  # (Interrupted included) the temporary files are gone: end the worker
        if _in_worker():
            os._exit(128 + (exc.signum if isinstance(exc, Interrupted) else 2))
        raise
    finally:
        _BUSY = False


def _in_worker() -> bool:
    import multiprocessing

    return multiprocessing.parent_process() is not None


def _log_name(log: str) -> str:
    return "stdin" if log == "-" else os.path.basename(log)


def _out_names(logs: Sequence[str]) -> list[str]:
    return ["stdin" if p == "-" else os.path.splitext(os.path.basename(p))[0] for p in logs]


def estimate_outputs(logs: Sequence[str], output: str | None = None, out_dir: str | None = None,
                     summary: str | None = None, plot: str | None = None,
                     suffix: str = ".estimate.csv") -> list[tuple[str, str]]:
    """Every file :func:`estimate_logs` would write, as (option, path) pairs (``--out-dir``'s generated
    names included), for :func:`piezo_uio.files.outputs.check_paths`; checks each one's format by extension."""
    from piezo_uio.files.outputs import output_format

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
        for name in _out_names(logs):
            outs.append(("--out-dir", os.path.join(out_dir, name + suffix)))
            if plot:
                outs.append(("--plot", plot_path_for(plot, name)))
    if summary:
        output_format(summary, "json", "--summary")
        outs.append(("--summary", summary))
    return outs


def _cpus() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _run_pool(job_list, jobs: int) -> list[dict]:
    """The jobs in ``jobs`` worker processes; on an interruption (SIGINT, SIGTERM, SIGHUP in this process)
    the workers are stopped (SIGTERM: each removes its temporary files), waited for, and the
    interruption is raised again."""
    import signal

    from piezo_uio.pipeline.signals import future_result

    pool = ProcessPoolExecutor(max_workers=jobs, initializer=_worker_init)
    try:
        futures = [pool.submit(_one, job) for job in job_list]
        results = [future_result(f) for f in futures]  # (in order, as pool.map)
    except BaseException:
        procs = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            try:
                p.send_signal(signal.SIGTERM) if hasattr(p, "send_signal") else os.kill(p.pid, signal.SIGTERM)
            except (OSError, ValueError):
                pass
        for p in procs:
            p.join(timeout=10)
            if p.is_alive():  # pragma: no cover - a worker that does not end on SIGTERM
                p.kill()
                p.join(timeout=5)
        raise
    pool.shutdown(wait=True)
    return results


def estimate_logs(observer, logs: Sequence[str], output: str | None = None, out_dir: str | None = None,
                  summary: str | None = None, plot: str | None = None, columns: str | None = None,
                  jobs: int = 1, quiet: bool = False, resample: bool = False,
                  echo: Callable[[str], None] | None = None, states: bool = True) -> list[dict]:
    """One log to ``output``, or many logs to ``out_dir/<name>.estimate.csv`` (``jobs`` in parallel).

    With several logs, a log that fails is reported and the others go on; the call then raises a
    LogError naming every failed log (after the others are written). Every log prints the same console
    line (:func:`summary_line`), whatever ``jobs``; ``plot`` with several logs writes one figure per log
    (:func:`plot_path_for`).

    ``summary`` (JSON): one log -> one object; several logs -> a list of them, in the order of ``logs``.
    The object: ``log``, ``output`` (file names), ``method``, ``samples``, ``invalid_samples``,
    ``duration_s``, ``sample_time_s``, ``warnings`` (list of strings) and, when the log has Fy, Fz,
    ``errors``: ``{"Fy": {"max_error_mN", "rms_error_mN", "samples"}, "Fz": {...}}``. A log that failed
    (several logs only) is ``{"log", "error"}``."""
    from piezo_uio.files.outputs import check_paths

    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise PiezoUIOError(f"--jobs: must be an integer >= 1, got {jobs!r}")
    if output is not None and out_dir is not None:
        raise PiezoUIOError("estimate: give -o OUT (one log) or --out-dir DIR, not both")
    if output is None and out_dir is None:
        raise PiezoUIOError("estimate: give -o OUT (one log) or --out-dir DIR")
    logs = [os.fspath(p) for p in logs]
    # no output may be an input or another output (the same file, not just the same name)
    check_paths([("LOG", p) for p in logs], estimate_outputs(logs, output, out_dir, summary, plot))
    if output is not None:
        if len(logs) != 1:
            raise PiezoUIOError("estimate: -o takes one log; use --out-dir for several")
        res = estimate_log(observer, logs[0], output, summary=summary, plot=plot, columns=columns, quiet=quiet,
                           resample=resample, echo=echo, states=states)
        return [res]
    names = _out_names(logs)
    if len(set(names)) != len(names):
        raise PiezoUIOError("estimate: two logs have the same file name; their outputs would collide in --out-dir")
    cap = min(jobs, len(logs), _cpus())
    if cap < jobs and echo is not None and not quiet:
        echo(f"note: --jobs {jobs} capped at {cap} (at most one worker per log and per CPU)")
    jobs = cap
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as exc:
        raise PiezoUIOError(f"--out-dir {out_dir}: cannot create: {exc.strerror or exc}") from None
    kw = {"columns": columns, "quiet": quiet or jobs > 1, "resample": resample, "states": states}
    job_list = []
    for log, name in zip(logs, names):
        per = dict(kw, plot=plot_path_for(plot, name) if plot else None, echo=echo if jobs == 1 else None)
        job_list.append((observer, log, os.path.join(out_dir, f"{name}.estimate.csv"), per))
    if jobs == 1:
        results = [_one(j) for j in job_list]
    else:
        results = _run_pool(job_list, jobs)
    failed = [r for r in results if "error" in r]
    if echo is not None:
        for r in results:
            if "error" in r:
                echo(f"failed: {r['error']}")
            elif jobs > 1 and not quiet:
                for w in r.get("warnings", []):
                    echo(f"warning: {r['log']}: {w}")
                echo(summary_line(r, os.path.join(out_dir, r["output"])))
    if summary:
        _write_json_atomic(summary, results)
    if failed:
        raise LogError(f"{len(failed)} of {len(logs)} logs failed: " + "; ".join(r["error"] for r in failed))
    return results
