"""identify's progress display (one line per stage when stderr is not a terminal, nothing with -q, a
bar on a terminal) and every command's output paths checked before any work."""

from __future__ import annotations

import io
import os
import re
import time

import pytest

from piezo_uio.cli import main
from piezo_uio.logs.progress import Stages
from test_identify_cli import _identify_args

#: the issue's bound for a bad output path: refused before any work (measured ~0.05 s in-process)
FAIL_FAST_S = 1.0



class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_stages_print_one_line_per_stage_when_piped_and_nothing_when_quiet():
    out = io.StringIO()
    with Stages("cmd", stream=out) as st:
        st.start("one")
        st.start("two")
        st.done("three (elsewhere)", 1.25)
    lines = out.getvalue().splitlines()
    assert [re.sub(r" \(\d+\.\d s\)$", "", ln) for ln in lines] == ["cmd: one", "cmd: two", "cmd: three (elsewhere)"]
    assert lines[2].endswith("(1.2 s)") or lines[2].endswith("(1.3 s)")
    assert [n for n, _ in st.times] == ["one", "two", "three (elsewhere)"]
    quiet = io.StringIO()
    with Stages("cmd", quiet=True, stream=quiet) as st:
        st.start("one")
    assert quiet.getvalue() == "" and [n for n, _ in st.times] == ["one"]  # (still timed)
    term = _Terminal()
    with Stages("cmd", total=2, stream=term) as st:
        st.start("one")
        st.start("two")
    assert "cmd" in term.getvalue() and "cmd: one (" not in term.getvalue()  # a bar, not the plain lines
    with pytest.raises(Exception, match="total"):
        Stages("cmd", total=-1)


def test_identify_shows_each_stage_once_piped_and_nothing_with_q(tmp_path, lab_logs, capsys):
    # (one class and one D(s) order: the subject is the display, not the fit)
    fast = ("--hysteresis", "pi", "--order", "3")
    assert main(_identify_args(lab_logs, tmp_path / "m.json", *fast)) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("identify: ")]
    names = [re.sub(r" \(\d+\.\d s\)$", "", ln)[len("identify: "):] for ln in lines]
    assert all(re.search(r" \(\d+\.\d s\)$", ln) for ln in lines), lines
    assert names[:4] == ["reading the logs", "checking the logs", "compliance from the pushes",
                         "D(s) from the steps"], names
    assert sorted(n.split(":")[0] for n in names[4:8]) == ["Gamma yy", "Gamma yz", "Gamma zy", "Gamma zz"], names
    assert names[8:] == ["writing the model"], names
    assert main(["-q", *_identify_args(lab_logs, tmp_path / "m2.json", *fast)]) == 0
    assert not [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("identify: ")]


def _commands(logs, bad, report):
    """Every command writing a file, with the output ``bad`` (identify's report folder: ``report``)."""
    log = logs["step_y"]
    cmds = {
        "identify": _identify_args(logs, bad),
        "design": ["design", "paper", "-o", bad],
        "estimate": ["estimate", "paper", log, "-o", bad],
        "simulate": ["simulate", "paper", log, "-o", bad],
        "excitation": ["excitation", "-o", bad],
        "export-header": ["export-header", "paper", "-o", bad + ".hpp"],
    }
    if report is not None:
        cmds["identify --report"] = _identify_args(logs, os.path.join(os.path.dirname(log), "ok.json"),
                                                   "--report", report)
    return cmds


@pytest.mark.parametrize("case", ["missing folder", "a file as folder", "unwritable folder"])
def test_every_output_path_is_checked_before_the_work(tmp_path, lab_logs, capsys, case):
    if case == "missing folder":
        # (a missing report folder is created by identify: not an error)
        bad, report = str(tmp_path / "missing" / "dir" / "out.csv"), None
    elif case == "a file as folder":
        (tmp_path / "file").write_text("x")
        bad, report = str(tmp_path / "file" / "out.csv"), str(tmp_path / "file" / "report")
    else:
        # /proc takes no new file, even for root (a mode-0500 folder does not stop root)
        if not os.path.isdir("/proc/self"):
            pytest.skip("no /proc: no folder that refuses a new file for every user")
        bad, report = "/proc/out.csv", "/proc/report"
    for name, argv in _commands(lab_logs, bad, report).items():
        t0 = time.perf_counter()
        code = main(argv)
        dt = time.perf_counter() - t0
        err = capsys.readouterr().err
        assert code == 1, (name, err)
        assert dt < FAIL_FAST_S, (name, dt)
        assert (report if name == "identify --report" else bad) in err, (name, err)
        assert "identify: " not in err  # no stage ran
    assert not (tmp_path / "missing").exists()


def test_identify_runs_with_one_blas_thread_and_no_huge_page_advice():
    """identify_from_chunks (the Python API: numpy already imported) holds BLAS to one thread and numpy's
    huge-page advice off while it runs (as the command line sets them before numpy is imported), and
    restores both after."""
    from threadpoolctl import threadpool_info

    from piezo_uio.identification.identify import _huge_page_switch, _lean_numpy

    switch = _huge_page_switch()
    if switch is None:
        pytest.skip("this numpy has no switch of its huge-page advice")
    before = switch(True)  # (known state: on)
    try:
        with _lean_numpy():
            assert all(p["num_threads"] == 1 for p in threadpool_info() if p["user_api"] == "blas")
            assert switch(False) is False  # off inside (switch returns the previous setting)
        assert switch(True) is True  # restored after
    finally:
        switch(before)
