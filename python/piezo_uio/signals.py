"""SIGTERM and SIGHUP handled like SIGINT: the running command unwinds (temporary files removed, worker
processes stopped) and the tool exits with 128 + the signal number (130 SIGINT, 143 SIGTERM, 129 SIGHUP).
The main thread waits on its reader and writer threads and on worker processes through :func:`queue_get`
and :func:`future_result`, so that this holds whichever of the process's threads the kernel delivers
the signal to."""

from __future__ import annotations

import signal
import threading

__all__ = ["Interrupted", "install", "queue_get", "future_result"]


class Interrupted(KeyboardInterrupt):
    """Raised in the main thread by SIGTERM / SIGHUP (a KeyboardInterrupt, so that everything that cleans
    up after Ctrl-C cleans up after these too); ``signum`` is the signal's number."""

    def __init__(self, signum: int):
        super().__init__(f"signal {signum}")
        self.signum = int(signum)


def _raise(signum, _frame) -> None:
    # once is enough: a second signal during the clean-up must not interrupt the clean-up itself
    for s in _SIGNALS:
        try:
            signal.signal(s, signal.SIG_IGN)
        except (OSError, ValueError):  # pragma: no cover
            pass
    raise Interrupted(signum)


_SIGNALS = tuple(getattr(signal, n) for n in ("SIGTERM", "SIGHUP") if hasattr(signal, n))


def install() -> dict:
    """SIGTERM and SIGHUP raise :class:`Interrupted` in the main thread (call from the main thread).
    Returns the previous handlers, for :func:`restore`."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {s: signal.signal(s, _raise) for s in _SIGNALS}


def restore(previous: dict) -> None:
    """Put back the handlers that :func:`install` replaced."""
    for s, h in previous.items():
        signal.signal(s, h if h is not None else signal.SIG_DFL)


def exit_code(exc: BaseException) -> int:
    """128 + the signal number of an interruption (130 for a plain KeyboardInterrupt)."""
    return 128 + exc.signum if isinstance(exc, Interrupted) else 130


#: [s] the longest that the main thread waits on another thread or process at a time. Python runs signal
#: handlers in the main thread only, and the kernel may deliver a signal sent to the process (Ctrl-C,
#: SIGTERM) to any of its threads: one that lands on a reader or pool thread does not wake a main thread
#: blocked on a lock, and the command would wait for input that never comes. Between these waits the
#: main thread runs the handler, so an interruption takes effect within this time whichever thread got it.
POLL_S = 0.05


def queue_get(q):
    """``q.get()`` (a :class:`queue.Queue`) in waits of :data:`POLL_S`, interruptible by any signal."""
    import queue

    while True:
        try:
            return q.get(timeout=POLL_S)
        except queue.Empty:
            continue


def future_result(future):
    """``future.result()`` (a :mod:`concurrent.futures` future) in waits of :data:`POLL_S`, interruptible by
    any signal."""
    from concurrent.futures import wait

    while not future.done():
        wait((future,), timeout=POLL_S)
    return future.result()
