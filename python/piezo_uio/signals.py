"""SIGTERM and SIGHUP handled like SIGINT: the running command unwinds (temporary files removed, worker
processes stopped) and the tool exits with 128 + the signal number (130 SIGINT, 143 SIGTERM, 129 SIGHUP)."""

from __future__ import annotations

import signal
import threading

__all__ = ["Interrupted", "install"]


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
