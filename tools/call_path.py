#!/usr/bin/env python3
"""Steps back up the import graph on the way from a file to the runtime.

Traces every call between the package's modules (``sys.setprofile``) while one path runs, and counts the
calls that go *up*: from a module into one that imports it (directly or through others), which only a
callback, an object handed down or an import circle allows; and the re-entries: calls from another
module back into one that is already further down the stack (set-up going back and forth). A layout that
reads like the data path has none or one. Paths:

* ``observer``: an observer file loaded and a short log estimated (``load_observer`` ->
  ``estimate_log`` -> ``Estimator``), the path of ``piezo-uio estimate OBS LOG``;
* ``demo``: the force-estimation part of ``piezo-uio demo`` (design of every method, the paper's two
  scenarios simulated and estimated);
* ``lab`` (about a minute): the lab simulator's end to end, calibration logs -> identify -> design ->
  estimate (``piezo-uio demo``'s last part).

A decorator's wrapper is transparent: the call it forwards counts from the wrapper's caller; a generator
resumed by its consumer (a chain of block iterators, each wrapping the one below) is data flowing on, not
a call.

``python tools/call_path.py [observer|demo|lab ...]`` (default: observer and demo) prints, per path, the count and each distinct upward
call (caller module -> callee module: function).
"""

from __future__ import annotations

import argparse
import inspect
import os
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import import_graph  # noqa: E402  (the graph of the same tree)

PACKAGE_DIR = import_graph.ROOT / import_graph.PACKAGE
GENERATOR_FLAGS = inspect.CO_GENERATOR | inspect.CO_COROUTINE | inspect.CO_ASYNC_GENERATOR


def _importers(edges: dict[str, set[str]]) -> dict[str, set[str]]:
    """module -> every module that imports it, directly or through others."""
    up: dict[str, set[str]] = {m: set() for m in edges}
    for m in edges:  # depth-first over each module's imports
        seen, stack = set(), list(edges[m])
        while stack:
            t = stack.pop()
            if t in seen or t not in edges:
                continue
            seen.add(t)
            stack.extend(edges[t])
        for t in seen:
            up[t].add(m)
    return up


def trace(run) -> list[tuple[str, str, str, str]]:
    """The distinct upward calls and re-entries (kind, caller, callee, function) while ``run()`` runs.

    ``up``: the callee's module imports the caller's; ``re-entry``: a call from another module back
    into a module that is already further down the stack (set-up going back and forth between two
    modules, e.g. a parser and the module that called it)."""
    edges, _ = import_graph.graph()
    importers = _importers(edges)
    root = str(import_graph.ROOT) + os.sep
    names: dict[str, str | None] = {}

    def module_of(filename: str) -> str | None:
        if filename not in names:
            p = Path(filename)
            names[filename] = (import_graph.module_name(p, import_graph.ROOT)
                               if filename.startswith(root) and p.suffix == ".py" else None)
        return names[filename]

    found: dict[tuple[str, str, str], None] = {}

    def profile(frame, event, arg):
        if event != "call" or frame.f_back is None:
            return
        if frame.f_code.co_flags & GENERATOR_FLAGS and frame.f_lasti > 0:
            return  # a generator resumed by its consumer: data flowing on, not a call
        callee = module_of(frame.f_code.co_filename)
        back = frame.f_back
        while back.f_code.co_name == "wrapper" and back.f_back is not None:  # a decorator is transparent
            back = back.f_back
        caller = module_of(back.f_code.co_filename)
        if callee and caller and callee != caller and callee in importers.get(caller, ()):
            found.setdefault(("up", caller, callee, frame.f_code.co_name), None)
        if callee and caller and callee != caller:  # back and forth: callee already on the stack below
            outer = back.f_back
            while outer is not None:
                m = module_of(outer.f_code.co_filename) if outer.f_code.co_name != "wrapper" else None
                if m == callee:
                    found.setdefault(("re-entry", caller, callee, frame.f_code.co_name), None)
                    break
                outer = outer.f_back

    sys.setprofile(profile)
    try:
        run()
    finally:
        sys.setprofile(None)
    return list(found)


def observer_path(workdir: str):
    """Set-up of the ``observer`` path; returns what it runs (an observer file and a log written first)."""
    import numpy as np

    from piezo_uio import design_observer, load_model, load_observer
    from piezo_uio.logs import LogChunk, write_log_csv
    from piezo_uio.pipeline.estimate import estimate_log

    obs_path = os.path.join(workdir, "obs.json")
    design_observer(load_model("paper")).save(obs_path)
    t = np.arange(2000) * 5e-5
    zero = np.zeros(t.size)
    log = os.path.join(workdir, "log.csv")
    write_log_csv(log, LogChunk(t=t, U=np.c_[zero + 1.0, zero], delta=np.c_[zero + 4.7, zero],
                                F=None, first_row=0))

    def run():
        estimate_log(load_observer(obs_path), log, os.path.join(workdir, "out.csv"), quiet=True)

    return run


def demo_path(workdir: str):
    """Set-up of the ``demo`` path; returns what it runs."""
    from piezo_uio import load_model
    from piezo_uio.sim.demo_estimation import run_methods

    model = load_model("paper")
    return lambda: run_methods(model)


def lab_path(workdir: str):
    """Set-up of the ``lab`` path (slow: identify on the lab simulator's logs); returns what it runs."""
    from piezo_uio.sim.labsim import end_to_end

    return lambda: end_to_end(os.path.join(workdir, "lab"), echo=lambda msg: None)


PATHS = {"observer": observer_path, "demo": demo_path, "lab": lab_path}
DEFAULT_PATHS = ("observer", "demo")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="*", metavar="PATH", help=f"one of {', '.join(PATHS)} (default: {' '.join(DEFAULT_PATHS)})")
    a = ap.parse_args(argv)
    unknown = [n for n in a.paths if n not in PATHS]
    if unknown:
        ap.error(f"unknown path(s) {', '.join(unknown)}: expected {', '.join(PATHS)}")
    for name in a.paths or DEFAULT_PATHS:
        with tempfile.TemporaryDirectory() as d:
            calls = trace(PATHS[name](d))
        up = [c for c in calls if c[0] == "up"]
        print(f"{name}: {len(up)} distinct call(s) back up the import graph, "
              f"{len(calls) - len(up)} re-entr{'y' if len(calls) - len(up) == 1 else 'ies'}")
        for kind, caller, callee, fn in calls:
            print(f"  {kind:8s} {caller} -> {callee}: {fn}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
