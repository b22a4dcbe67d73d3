"""SIGTERM and SIGHUP handled like SIGINT: the running command unwinds (temporary files removed, worker
processes stopped) and the tool exits with 128 + the signal number (130 SIGINT, 143 SIGTERM, 129 SIGHUP).
The first of them is enough: the others are ignored from then on, so that nothing interrupts the
clean-up. The main thread waits on its reader and writer threads and on worker processes through
:func:`queue_get` and :func:`future_result`, so that this holds whichever of the process's threads the
kernel delivers the signal to."""

from __future__ import annotations

import signal
import threading

__all__ = ["Interrupted", "install", "restore", "ignore_all", "raise_for", "exit_code", "queue_get",
           "future_result"]


class Interrupted(KeyboardInterrupt):
    """Raised in the main thread by SIGTERM / SIGHUP (a KeyboardInterrupt, so that everything that cleans
    up after Ctrl-C cleans up after these too); ``signum`` is the signal's number."""

    def __init__(self, signum: int):
        super().__init__(f"signal {signum}")
        self.signum = int(signum)


#: the signals that interrupt a command
_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


def ignore_all() -> None:
    """From now on, ignore every signal of :data:`_SIGNALS`: the first interruption is enough, and a
    second one (Ctrl-C pressed twice, or the SIGTERM with which the main process stops a worker that got
    Ctrl-C too) must not interrupt the clean-up of the first (temporary files left behind)."""
    for s in _SIGNALS:
        if signal.getsignal(s) is signal.SIG_IGN:  # (ignored already, as under nohup: left so)
            continue
        try:
            # (a Python handler that does nothing, not SIG_IGN: a signal already received by the C handler
            # and not yet run would then print "Signal 15 ignored due to race condition")
            signal.signal(s, _ignore)
        except (OSError, ValueError):  # pragma: no cover - not the main thread
            pass


def _ignore(_signum, _frame) -> None:
    pass


def raise_for(signum: int) -> None:
    """Raise the interruption of signal ``signum``: KeyboardInterrupt for SIGINT, else :class:`Interrupted`."""
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Interrupted(signum)


def _raise(signum, _frame) -> None:
    ignore_all()
    raise_for(signum)


def install(handler=_raise) -> dict:
    """SIGINT, SIGTERM and SIGHUP call ``handler`` (by default: ignore the others from then on and raise
    :func:`raise_for` in the main thread). A signal that the process ignores when this is called stays
    ignored: ``nohup`` (SIGHUP) and a shell's background job (SIGINT) keep their meaning. Call from the
    main thread; returns the previous handlers, for :func:`restore`."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    previous = {}
    for s in _SIGNALS:
        if signal.getsignal(s) is signal.SIG_IGN:
            continue
        previous[s] = signal.signal(s, handler)
    return previous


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
