"""Progress displays of the long commands: a bar over the samples of a log (:func:`progress`) and the
stages of a command (:class:`Stages`, e.g. identify's reading, compliance, D(s) fits, Gamma fits)."""

from __future__ import annotations

import sys
import time
from typing import Any

from piezo_uio.errors import PiezoUIOError

__all__ = ["progress", "Stages"]


def _is_terminal(stream) -> bool:
    return bool(hasattr(stream, "isatty") and stream.isatty())


def progress(total: int | None, desc: str = "", quiet: bool = False, unit: str = "samples") -> Any:
    """A tqdm progress bar on stderr; disabled when ``quiet`` or when stderr is not a terminal.

    Use as a context manager and call ``.update(n)``; a disabled bar costs nothing.
    """
    from tqdm import tqdm

    disable = bool(quiet) or not _is_terminal(sys.stderr)
    return tqdm(total=total, desc=desc, unit=unit, unit_scale=True, disable=disable, file=sys.stderr,
                leave=False, dynamic_ncols=True)


class Stages:
    """The stages of a command, shown as they end: a tqdm bar on a terminal (stderr), one plain line
    per stage (``desc: name (1.2 s)``) when stderr is not a terminal, nothing when ``quiet``.

    ``start(name)`` ends the stage before (if any) and begins ``name``; ``end()`` ends it; ``close()``
    (or the end of a ``with`` block) ends the last one and the display. ``times`` holds (name, wall seconds) of every stage ended, shown
    or not (the benchmarks read it). ``total``: the number of stages expected (the bar's length; None
    when unknown)."""

    def __init__(self, desc: str = "", total: int | None = None, quiet: bool = False, stream=None):
        if total is not None and (not isinstance(total, int) or total < 0):
            raise PiezoUIOError(f"Stages: total must be None or an int >= 0, got {total!r}")
        self.desc = str(desc)
        self.quiet = bool(quiet)
        self.stream = stream if stream is not None else sys.stderr
        self.times: list[tuple[str, float]] = []
        self._name: str | None = None
        self._t0 = 0.0
        self._bar = None
        if not self.quiet and _is_terminal(self.stream):
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=self.desc, unit="stage", file=self.stream, leave=False,
                             dynamic_ncols=True, bar_format="{desc}: {n_fmt}/{total_fmt} [{elapsed}] {postfix}")

    def start(self, name: str) -> None:
        """End the current stage and begin ``name``."""
        self.end()
        self._name = str(name)
        self._t0 = time.perf_counter()
        if self._bar is not None:
            self._bar.set_postfix_str(self._name)

    def done(self, name: str, seconds: float) -> None:
        """A stage timed elsewhere (e.g. in a worker process) has ended after ``seconds``."""
        self.end()
        self._show(str(name), float(seconds))

    def note(self, text: str) -> None:
        """What runs now, on the bar only (e.g. stages running in worker processes)."""
        if self._bar is not None:
            self._bar.set_postfix_str(str(text))

    def _show(self, name: str, dt: float) -> None:
        self.times.append((name, dt))
        if self._bar is not None:
            self._bar.update(1)
        elif not self.quiet:
            print(f"{self.desc}: {name} ({dt:.1f} s)", file=self.stream, flush=True)

    def end(self) -> None:
        """End the current stage (if any); the display stays open for more."""
        if self._name is None:
            return
        name, self._name = self._name, None
        self._show(name, time.perf_counter() - self._t0)

    def close(self) -> None:
        """End the last stage (and the bar)."""
        self.end()
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> "Stages":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:  # a failed stage is not reported as done
            self._name = None
        self.close()
