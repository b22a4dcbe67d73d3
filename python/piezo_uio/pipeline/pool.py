"""``estimate --jobs N``: logs estimated in worker processes, and what a worker does on SIGINT, SIGTERM
and SIGHUP (in a job: unwind, so that the job's temporary files are removed, then end; between jobs:
end at once)."""

from __future__ import annotations

import multiprocessing
import os
import signal
from concurrent.futures import ProcessPoolExecutor

from piezo_uio.errors import PiezoUIOError
from piezo_uio.pipeline.outputs import log_name
from piezo_uio.pipeline.signals import Interrupted, future_result, ignore_all, install, raise_for

__all__ = ["run_job", "run_in_workers", "usable_cpus"]

#: a --jobs worker is running a job (read by its signal handler, _worker_signal)
_IN_JOB = False


def _worker_signal(signum, _frame) -> None:
    """A --jobs worker's SIGINT / SIGTERM / SIGHUP: in a job, the interruption is raised (the job's
    outputs are cleaned up, then :func:`run_job` ends the worker); between jobs there is nothing to clean up and
    the worker ends at once (an interruption raised in the pool's own loop would print its traceback)."""
    ignore_all()
    if not _IN_JOB:
        os._exit(128 + signum)
    raise_for(signum)


def _worker_init() -> None:
    """In a --jobs worker: SIGINT, SIGTERM and SIGHUP go through :func:`_worker_signal`."""
    install(_worker_signal)


def run_job(job):
    """One job ``(function, observer, log, output, keywords)``: ``function(observer, log, output, **keywords)``'s
    result, or ``{"log", "error"}`` when it fails on bad input (the other logs go on)."""
    global _IN_JOB
    function, observer, log, out, kw = job
    _IN_JOB = True
    try:
        return function(observer, log, out, **kw)
    except PiezoUIOError as exc:
        return {"log": log_name(log), "error": str(exc)}
    except KeyboardInterrupt as exc:  # (Interrupted included) the temporary files are gone: end the worker
        if _in_worker():
            os._exit(128 + (exc.signum if isinstance(exc, Interrupted) else 2))
        raise
    finally:
        _IN_JOB = False


def _in_worker() -> bool:
    return multiprocessing.parent_process() is not None


def usable_cpus() -> int:
    """The CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def run_in_workers(job_list, jobs: int) -> list[dict]:
    """The jobs (:func:`run_job`) in ``jobs`` worker processes, results in order; on an interruption
    (SIGINT, SIGTERM, SIGHUP in this process) the workers are stopped (SIGTERM: each removes its
    temporary files), waited for, and the interruption is raised again."""
    pool = ProcessPoolExecutor(max_workers=jobs, initializer=_worker_init)
    try:
        futures = [pool.submit(run_job, job) for job in job_list]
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
