"""One consistent command line (issue 14): -v / -q before or after the subcommand, ``python -m
piezo_uio``, export-header from MODEL or 'paper', every option's help states its default, and every
help fits one screen; the design report reads at a glance."""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys

import pytest

from piezo_uio.cli import _parser, main

#: one screen: an 80-column terminal of 24 lines (argparse wraps to COLUMNS); the options beyond the common
#: ones are in each command's --help-all
SCREEN_LINES = 24
SCREEN_COLUMNS = 80
#: lines left free in estimate's help for the options still to come (the initial state, the initial force)
ESTIMATE_HEADROOM = 2


def _subparsers(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    raise AssertionError("no subcommands")


def _help_text(p: argparse.ArgumentParser, monkeypatch) -> str:
    monkeypatch.setenv("COLUMNS", "80")
    return p.format_help()


def test_every_help_fits_one_screen(monkeypatch):
    p = _parser()
    texts = {"piezo-uio": _help_text(p, monkeypatch)}
    texts.update({name: _help_text(sp, monkeypatch) for name, sp in _subparsers(p).items()})
    assert {"demo", "simulate", "identify", "design", "estimate", "export-header"} <= set(texts)
    for name, text in texts.items():
        n = len(text.splitlines())
        room = SCREEN_LINES - (ESTIMATE_HEADROOM if name == "estimate" else 0)
        assert n <= room, f"{name} --help is {n} lines at 80 columns (at most {room}):\n{text}"
        wide = [ln for ln in text.splitlines() if len(ln) > SCREEN_COLUMNS]
        assert not wide, f"{name} --help has lines wider than {SCREEN_COLUMNS} columns: {wide}"
        usage = text.split("\n\n")[0].splitlines()
        assert usage[0].startswith("usage: ") and all(len(ln) <= SCREEN_COLUMNS for ln in usage), usage


def test_help_all_shows_every_option_and_help_hides_the_aliases(monkeypatch, capsys):
    """--help is the common options; --help-all every one of them (the usual habit of tools with many
    options); the old spellings (--sine-y, --out, --report) work but are not shown."""
    monkeypatch.setenv("COLUMNS", "80")
    for name, sp in _subparsers(_parser()).items():
        with pytest.raises(SystemExit):
            main([name, "--help-all"] if any("--help-all" in a.option_strings for a in sp._actions)
                 else [name, "--help"])
        text = capsys.readouterr().out
        for a in sp._actions:
            shown = [o for o in a.option_strings if o not in ("--sine-y", "--sine-z", "--out", "--report")]
            if shown and a.help != argparse.SUPPRESS:
                assert shown[-1] in text, f"{name} --help-all does not show {shown[-1]}"
        for alias in ("--sine-y", "--sine-z", "--out ", "--report"):
            assert alias not in text, f"{name}: the alias {alias.strip()} is shown"
    with pytest.raises(SystemExit):
        main(["estimate", "--help"])
    short = capsys.readouterr().out
    assert "--help-all" in short and "--jobs" not in short


def test_verbose_help_says_what_it_does_where_it_does_something(monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    for name, sp in _subparsers(_parser()).items():
        v = next(a for a in sp._actions if "-v" in a.option_strings)
        text = v.help.replace("\0more\0", "")
        if name in ("identify", "excitation"):  # (no model is loaded: nothing to note)
            assert "no notes" in text, (name, text)
        else:
            assert "normalisation" in text, (name, text)


def test_every_option_states_its_default_once():
    for name, sp in _subparsers(_parser()).items():
        for a in sp._actions:
            if not a.option_strings or isinstance(a, argparse._HelpAction) or a.required:
                continue
            assert a.help and a.help.replace("%(default)s", "").count("default") == 1, \
                f"{name} {a.option_strings[0]}: help without its default, or with two: {a.help!r}"
            assert "(default: off)" in a.help or not re.search(r"\d(e-?\d+)? \(default: off\)", a.help), a.help


@pytest.mark.parametrize("where", ["before", "after"])
def test_verbose_and_quiet_before_or_after_the_subcommand(tmp_path, capsys, where):
    out = tmp_path / "obs.json"
    args = ["design", "paper", "-o", str(out)]
    argv = ["-q", *args] if where == "before" else [*args, "-q"]
    assert main(argv) == 0
    assert capsys.readouterr().out == ""  # quiet: no report
    assert json.loads(out.read_text())["format"] == "piezo_uio.observer"
    ns = _parser().parse_args(["-v", "estimate", "paper", "x.csv", "-o", "y.csv"])
    assert ns.verbose is True and not getattr(ns, "quiet", False)  # the subcommand does not reset it
    ns = _parser().parse_args(["estimate", "paper", "x.csv", "-o", "y.csv", "-v"])
    assert ns.verbose is True


def test_verbose_and_quiet_together_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["design", "paper", "-o", "x.json", "-v", "-q"])
    assert exc.value.code == 2 and "exclude each other" in capsys.readouterr().err


def test_python_dash_m(tmp_path):
    r = subprocess.run([sys.executable, "-m", "piezo_uio", "--help"], capture_output=True, text=True,
                       env={**os.environ, "COLUMNS": "80"})
    assert r.returncode == 0 and "export-header" in r.stdout and r.stdout.startswith("usage: piezo-uio")
    r = subprocess.run([sys.executable, "-m", "piezo_uio", "design", "nonexistent.json", "-o", str(tmp_path / "o.json")],
                       capture_output=True, text=True)
    assert r.returncode == 1 and "nonexistent.json" in r.stderr and "Traceback" not in r.stderr


def test_export_header_from_paper_and_from_a_model_file(tmp_path):
    from piezo_uio.model.loader import load_model

    assert main(["export-header", "paper", "-o", str(tmp_path / "p.hpp"), "-q"]) == 0
    load_model("paper").save(str(tmp_path / "m.json"))
    assert main(["export-header", str(tmp_path / "m.json"), "-o", str(tmp_path / "m.hpp"), "-q"]) == 0
    assert main(["design", "paper", "-o", str(tmp_path / "obs.json"), "-q"]) == 0
    assert main(["export-header", str(tmp_path / "obs.json"), "-o", str(tmp_path / "o.hpp"), "-q"]) == 0
    # the same default design each way: the same header
    assert (tmp_path / "p.hpp").read_text() == (tmp_path / "o.hpp").read_text() == (tmp_path / "m.hpp").read_text()
    assert main(["export-header", "paper", "--method", "kalman", "-o", str(tmp_path / "k.hpp"), "-q"]) == 0
    assert (tmp_path / "k.hpp").read_text() != (tmp_path / "p.hpp").read_text()


def test_design_report_reads_at_a_glance(capsys, tmp_path):
    assert main(["design", "paper", "-o", str(tmp_path / "obs.json")]) == 0
    text = capsys.readouterr().out
    first = text.splitlines()[0]
    # the verdict: method, stable, force bandwidth, noise, the slowest invariant zero
    for needle in ("uio observer: stable", "force bandwidth 40.0 / 40.0 Hz", "force noise", "nm sensor noise",
                   "slowest invariant zero 498 Hz"):
        assert needle in first, first
    assert "[[" not in text and not re.search(r"\.\d{9,}", text)  # no raw arrays, no 12-digit floats
    # the four poles at z = 0 as deadbeat, not as "52535 Hz, damping 0.98"
    assert "4 x deadbeat (z = 0)" in text and "5253" not in text and "5338" not in text
    assert "margin to the unit circle" in text
    # the observer file keeps the full report data
    rep = json.loads((tmp_path / "obs.json").read_text())["report"]
    assert len(rep["observer_poles"]) == 20 and isinstance(rep["steady_state_gain"][0][1], float)
    assert rep["stability_margin"] == pytest.approx(1 - rep["spectral_radius"], abs=0)


def test_unstable_report_says_so_first():
    from piezo_uio.observer.report import format_design_report

    text = format_design_report({"method": "uio", "stable": False, "spectral_radius": 1.0021,
                                 "stability_margin": -0.0021, "observer_poles": [], "invariant_zeros": []})
    assert text.splitlines()[0].startswith("uio observer: UNSTABLE (spectral radius 1.00210")


def _small_logs(tmp_path, names=("a", "b")):
    import numpy as np

    from piezo_uio.logs import LogChunk, write_log_csv
    from piezo_uio.model.loader import load_model
    from piezo_uio.sim import scenarios

    model = load_model("paper")
    exp = scenarios.fig6_pushes(model.sample_time, duration=0.3, starts=(0.05, 0.15), rise=0.05, hold=0.02)
    paths = []
    for i, n in enumerate(names):
        lab = scenarios.simulate_lab(model, exp, noise_rms=0.005, seed=i)
        p = tmp_path / f"{n}.csv"
        write_log_csv(p, LogChunk(t=exp["t"], U=exp["U"], delta=lab["delta"], F=exp["F"], first_row=0))
        paths.append(str(p))
    assert np.any(exp["F"])
    return paths


def _estimate_lines(out: str) -> list[str]:
    return sorted(line for line in out.splitlines() if " samples, " in line)


def test_many_logs_behave_like_one(tmp_path, capsys):
    logs = _small_logs(tmp_path)
    assert main(["design", "paper", "-o", str(tmp_path / "obs.json"), "-q"]) == 0
    obs = str(tmp_path / "obs.json")
    # one log: the console line with its error figures, the summary object
    assert main(["estimate", obs, logs[0], "-o", str(tmp_path / "one.csv"), "--summary", str(tmp_path / "one.json")]) == 0
    one_line = _estimate_lines(capsys.readouterr().out)
    assert len(one_line) == 1 and "Fy error max" in one_line[0] and "Fz error max" in one_line[0]
    one = json.loads((tmp_path / "one.json").read_text())
    # several logs, sequential and in parallel: the same line per log, a list of the same objects
    lines = {}
    for jobs in ("1", "2"):
        d = tmp_path / f"out{jobs}"
        assert main(["estimate", obs, *logs, "--out-dir", str(d), "--jobs", jobs, "--summary",
                     str(tmp_path / f"s{jobs}.json"), "--plot", str(tmp_path / f"p{jobs}.png")]) == 0
        lines[jobs] = _estimate_lines(capsys.readouterr().out)
        summ = json.loads((tmp_path / f"s{jobs}.json").read_text())
        assert isinstance(summ, list) and [s["log"] for s in summ] == ["a.csv", "b.csv"]
        assert set(summ[0]) == set(one) and summ[0]["errors"] == one["errors"]
        for n in ("a", "b"):  # --plot named per log
            assert (tmp_path / f"p{jobs}-{n}.png").stat().st_size > 10_000
    assert len(lines["1"]) == 2 and [ln.replace("out1", "outN") for ln in lines["1"]] == \
        [ln.replace("out2", "outN") for ln in lines["2"]]
    assert lines["1"][0].split(" -> ")[0] == one_line[0].split(" -> ")[0]


def test_option_choices_are_the_modules_vocabularies():
    # the command line spells its choices out so that `piezo-uio --help` imports nothing heavy; each list
    # must be the vocabulary of the module that owns the rule
    from piezo_uio.export.header import SCALARS
    from piezo_uio.identification.excitation import PROFILES
    from piezo_uio.identification.steps import METHODS as STEP_ESTIMATORS
    from piezo_uio.observer.file import METHODS

    def choices(command: str, option: str):
        for a in _subparsers(_parser())[command]._actions:
            if option in a.option_strings:
                return list(a.choices)
        raise AssertionError(f"{command} has no {option}")

    assert choices("design", "--method") == ["auto", *METHODS]
    assert choices("estimate", "--method") == ["auto", *METHODS]
    assert choices("identify", "--method") == list(STEP_ESTIMATORS)
    assert choices("excitation", "--profile") == [p.replace("_", "-") for p in PROFILES]
    assert choices("export-header", "--scalar") == list(SCALARS)
