"""Hostile inputs and outputs (issue 13): every case asserts the exit code, exactly one line on stderr
naming the file, no traceback, the input files byte-identical, and nothing left behind (no temporary
or partial file in the output directory).

Most cases run ``piezo_uio.cli.main`` in this process (stderr captured: an uncaught exception would fail
the test, which is what "no traceback" means); standard input / output, signals and --jobs run the tool
as a subprocess.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import stat
import struct
import subprocess
import sys
import threading
import time
import zlib

import numpy as np
import pytest

from piezo_uio.cli import main
from piezo_uio.limits import INPUT_LIMIT, MAT5_MAX_BYTES, MAX_LINE_BYTES

CLI = [sys.executable, "-c", "from piezo_uio.cli import entry; entry()"]  # as the piezo-uio script


# ------------------------------------------------------------------------------------------- helpers
def snapshot(d) -> dict:
    """Every entry under d: relative path -> (kind, sha256 of the content or the link target)."""
    out = {}
    for root, dirs, files in os.walk(d):
        for name in dirs + files:
            p = os.path.join(root, name)
            rel = os.path.relpath(p, d)
            st = os.lstat(p)
            if stat.S_ISLNK(st.st_mode):
                out[rel] = ("link", os.readlink(p))
            elif stat.S_ISREG(st.st_mode):
                with open(p, "rb") as f:
                    out[rel] = ("file", hashlib.sha256(f.read()).hexdigest())
            else:
                out[rel] = ("other", stat.S_IFMT(st.st_mode))
    return out


def run(args, capsys):
    """main(args) in this process -> (exit code, stdout, stderr)."""
    rc = main([str(a) for a in args])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def assert_one_line_error(err: str, *names: str) -> None:
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1, f"expected one line on stderr, got {err!r}"
    assert lines[0].startswith("piezo-uio: "), err
    assert "Traceback" not in err
    for n in names:
        assert n in lines[0], f"{n!r} not named in {lines[0]!r}"


def refused(tmp, args, capsys, *names, code=(1, 2)):
    """The command fails with one line naming ``names``; nothing in ``tmp`` changed (inputs
    byte-identical, no file created, none left behind)."""
    before = snapshot(tmp)
    rc, _out, err = run(args, capsys)
    assert rc in code, (rc, err)
    assert_one_line_error(err, *names)
    assert snapshot(tmp) == before
    return err


def no_temp_files(d) -> None:
    left = [n for n in os.listdir(d) if n.endswith(".tmp")]
    assert not left, left


def rd(path, mode="r"):
    with open(path, mode) as f:
        return f.read()


def wr(path, text):
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)


def log_arrays(n=2000, force=False):
    t = np.arange(n) * 5e-5
    cols = [t, np.sin(t * 100), np.cos(t * 50), 0.1 * np.sin(t * 30), 0.05 * np.cos(t * 20)]
    if force:
        cols += [0.5 + 0 * t, 0 * t]
    return np.column_stack(cols)


def write_csv(path, a, names="t,Uy,Uz,y,z"):
    with open(path, "w") as f:
        f.write(names + "\n")
        for row in a:
            f.write(",".join(repr(float(v)) for v in row) + "\n")


@pytest.fixture(scope="module")
def obs_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("obs")
    p = d / "obs.json"
    assert main(["design", "paper", "-o", str(p), "-q"]) == 0
    return p


@pytest.fixture
def ws(tmp_path, obs_file):
    """A work folder with obs.json (the paper's observer), good.csv (2000 samples) and model.json."""
    shutil.copy(obs_file, tmp_path / "obs.json")
    write_csv(tmp_path / "good.csv", log_arrays())
    with open(obs_file) as f:
        model = json.load(f)["model"]
    (tmp_path / "model.json").write_text(json.dumps(model))
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        yield tmp_path
    finally:
        os.chdir(cwd)


# ------------------------------------------------------------------------- 1. no input overwritten
def test_estimate_output_onto_its_log_is_refused(ws, capsys):
    refused(ws, ["estimate", "obs.json", "good.csv", "-o", "good.csv"], capsys, "good.csv", "input")
    refused(ws, ["estimate", "obs.json", "good.csv", "-o", "./good.csv"], capsys, "./good.csv")
    refused(ws, ["estimate", "obs.json", "good.csv", "-o", str(ws / "good.csv")], capsys, "good.csv")


def test_outputs_onto_inputs_through_links_are_refused(ws, capsys):
    os.link("good.csv", "hard.csv")
    os.symlink("good.csv", "soft.csv")
    os.link("good.csv", "plot.png")
    os.link("obs.json", "obslink.json")
    refused(ws, ["estimate", "obs.json", "good.csv", "-o", "hard.csv"], capsys, "hard.csv", "good.csv")
    refused(ws, ["estimate", "obs.json", "good.csv", "-o", "soft.csv"], capsys, "soft.csv", "good.csv")
    refused(ws, ["estimate", "obs.json", "good.csv", "-o", "e.csv", "--plot", "plot.png"], capsys, "plot.png")
    refused(ws, ["estimate", "obs.json", "good.csv", "-o", "e.csv", "--summary", "obs.json"], capsys, "obs.json")
    refused(ws, ["estimate", "obs.json", "good.csv", "-o", "e.csv", "--summary", "obslink.json"], capsys,
            "obslink.json")


def test_summary_onto_the_output_is_refused(ws, capsys):
    os.symlink("e.csv", "s.json")  # (dangling: e.csv does not exist yet)
    refused(ws, ["estimate", "obs.json", "good.csv", "-o", "e.csv", "--summary", "s.json"], capsys, "s.json", "e.csv")


def test_out_dir_names_onto_an_input_are_refused_before_anything_is_read(ws, capsys):
    shutil.copy("good.csv", "a.csv")
    shutil.copy("good.csv", "a.estimate.csv")
    refused(ws, ["estimate", "obs.json", "a.csv", "a.estimate.csv", "--out-dir", "."], capsys, "a.estimate.csv")
    # with several logs, --plot x.png writes x-<log>.png: the figure of log b would replace the input x-b.png
    shutil.copy("good.csv", "b.csv")
    shutil.copy("good.csv", "x-b.png")
    refused(ws, ["estimate", "obs.json", "b.csv", "x-b.png", "--out-dir", "out", "--plot", "x.png"], capsys,
            "x-b.png")


def test_simulate_design_export_onto_their_input_are_refused(ws, capsys):
    shutil.copy("good.csv", "in.csv")
    refused(ws, ["simulate", "paper", "in.csv", "-o", "in.csv"], capsys, "in.csv")
    refused(ws, ["simulate", "model.json", "good.csv", "-o", "model.json"], capsys, "model.json")
    refused(ws, ["design", "model.json", "-o", "model.json"], capsys, "model.json")
    os.link("obs.json", "obs.hpp")
    refused(ws, ["export-header", "obs.json", "-o", "obs.hpp"], capsys, "obs.hpp", "obs.json")


def test_identify_report_and_output_onto_inputs_are_refused(ws, capsys):
    os.mkdir("rep")
    os.link("good.csv", "rep/identify_steps.png")
    logs = ["--step-y", "good.csv", "--step-z", "good.csv", "--sine-y", "good.csv", "--sine-z", "good.csv",
            "--push-y", "good.csv", "--push-z", "good.csv"]
    refused(ws, ["identify", *logs, "-o", "m.json", "--report", "rep"], capsys, "identify_steps.png")
    os.link("good.csv", "g.json")
    refused(ws, ["identify", *logs, "-o", "g.json"], capsys, "g.json")


def test_demo_out_onto_a_file_is_refused(ws, capsys):
    refused(ws, ["demo", "--out", "good.csv", "--no-estimation"], capsys, "good.csv")


# ----------------------------------------------------------------------- 2. special outputs
def test_dev_null_is_written_through_not_replaced(ws, capsys):
    before = os.stat("/dev/null")
    rc, _out, err = run(["estimate", "obs.json", "good.csv", "-o", "/dev/null", "--summary", "/dev/null", "-q"], capsys)
    assert rc == 0, err
    after = os.lstat("/dev/null")
    assert stat.S_ISCHR(after.st_mode) and after.st_ino == before.st_ino
    rc, _out, err = run(["simulate", "paper", "good.csv", "-o", "/dev/null", "-q"], capsys)
    assert rc == 0, err
    assert stat.S_ISCHR(os.lstat("/dev/null").st_mode)
    no_temp_files(ws)
    no_temp_files("/dev")


def test_a_symlinked_output_keeps_the_link_and_its_target_gets_the_data(ws, capsys):
    os.mkdir("real")
    os.symlink("real/e.csv", "e.csv")
    rc, _out, err = run(["estimate", "obs.json", "good.csv", "-o", "e.csv", "-q"], capsys)
    assert rc == 0, err
    assert os.path.islink("e.csv") and os.readlink("e.csv") == "real/e.csv"
    assert rd("real/e.csv").startswith("t,Fy_hat,Fz_hat")
    no_temp_files(ws)
    no_temp_files("real")


def test_fifo_output_is_written_through(ws):
    os.mkfifo("pipe.csv")
    got = []

    def drain():
        with open("pipe.csv", "rb") as f:
            got.append(f.read())

    th = threading.Thread(target=drain)
    th.start()
    res = subprocess.run(CLI + ["estimate", "obs.json", "good.csv", "-o", "pipe.csv", "-q"], capture_output=True,
                         timeout=120)
    th.join(timeout=30)
    assert res.returncode == 0, res.stderr
    assert stat.S_ISFIFO(os.lstat("pipe.csv").st_mode)
    assert got and got[0].count(b"\n") == 2001  # header + 2000 rows
    no_temp_files(ws)


def test_dash_writes_stdout_and_reads_stdin(ws):
    data = rd("good.csv", "rb")
    before = snapshot(ws)
    res = subprocess.run(CLI + ["estimate", "obs.json", "-", "-o", "-"], input=data, capture_output=True, timeout=120)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.decode().splitlines()
    assert lines[0].startswith("t,Fy_hat") and len(lines) == 2001  # only the data on stdout
    assert b"2000 samples" in res.stderr  # the status line went to stderr
    assert snapshot(ws) == before  # nothing written anywhere
    res = subprocess.run(CLI + ["simulate", "paper", "good.csv", "-o", "-"], capture_output=True, timeout=120)
    assert res.returncode == 0 and res.stdout.decode().startswith("t,Uy,Uz,Fy,Fz,y,z")


def test_two_outputs_on_stdout_are_refused(ws, capsys):
    refused(ws, ["estimate", "obs.json", "good.csv", "-o", "-", "--summary", "-"], capsys, "--summary")


# ------------------------------------------------------------- 3. one huge sample, overflow
@pytest.mark.parametrize("fmt", ["csv", "npy"])
@pytest.mark.parametrize("col,value", [(3, 1e308), (1, 1e308), (4, -1.7e308), (2, 3e38), (3, 2e6)])
def test_a_huge_sample_is_invalid_and_does_not_poison_the_estimate(ws, capsys, fmt, col, value):
    a = log_arrays(force=True)
    a[700, col] = value
    path = f"huge.{fmt}"
    if fmt == "csv":
        write_csv(path, a, "t,Uy,Uz,y,z,Fy,Fz")
    else:
        np.save(path, a)
    before = snapshot(ws)
    rc, out, err = run(["estimate", "obs.json", path, "-o", "e.npy", "--summary", "s.json"], capsys)
    assert rc == 0, err
    est = np.load("e.npy")
    assert np.all(np.isfinite(est))
    assert est[700, -1] == 0.0 and np.count_nonzero(est[:, -1] == 0) == 1  # only that row invalid
    text = rd("s.json")
    s = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in the summary"))
    assert s["invalid_samples"] == 1
    assert "treated as invalid" in out  # the warning says why
    after = snapshot(ws)
    assert {k: v for k, v in after.items() if k in before} == before
    assert set(after) - set(before) == {"e.npy", "s.json"}


def test_a_huge_sample_matches_a_nan_sample_exactly(ws, obs_file):
    """The observer treats 1e308 as it treats NaN: same outputs, bit for bit, before and after."""
    from piezo_uio.observer.file import load_observer
    from piezo_uio.runtime.plant import Estimator

    a = log_arrays()
    for scalar, huge in (("double", 1e308), ("double", 1.7e308), ("float", 3e38)):
        outs = []
        for v in (huge, np.nan):
            est = Estimator(load_observer(obs_file), scalar=scalar)
            b = a.copy()
            b[300, 3] = v
            b[900, 1] = -v
            r = est.run(b[:, 1:3], b[:, 3:5])
            outs.append(r)
        assert np.all(np.isfinite(outs[0].F_hat)) and np.all(np.isfinite(outs[0].x_hat))
        np.testing.assert_array_equal(outs[0].F_hat, outs[1].F_hat)  # exact: the same arithmetic
        np.testing.assert_array_equal(outs[0].status, outs[1].status)
        assert outs[0].status[300] != 0 and outs[0].status[900] != 0


def test_python_references_treat_huge_samples_as_invalid(obs_file):
    from piezo_uio import _core
    from piezo_uio.observer.file import load_observer
    from piezo_uio.reference.observer import ReferenceObserver
    from piezo_uio.reference.runtime_form import run_runtime_form

    assert _core.INPUT_LIMIT == INPUT_LIMIT  # one bound in C++ and Python
    obs = load_observer(obs_file)
    rng = np.random.default_rng(3)
    delta = 0.1 * rng.standard_normal((400, 2))
    g = rng.standard_normal((400, 4))
    for v in (1e308, 2 * INPUT_LIMIT):
        d = delta.copy()
        d[100, 0] = v
        dn = delta.copy()
        dn[100, 0] = np.nan
        for run_it in (lambda x: run_runtime_form(obs, x, g), lambda x: ReferenceObserver(obs).run(x, g)):
            r, rn = run_it(d), run_it(dn)
            assert r["delta_replaced"][100] and np.all(np.isfinite(r["F_hat"]))
            np.testing.assert_array_equal(r["F_hat"], rn["F_hat"])


def test_summary_never_holds_non_finite_numbers(ws, capsys):
    a = log_arrays(force=True)
    a[10, 5] = 1e308  # a huge reference force: its error overflows the sum of squares
    a[11, 5] = 1e308
    write_csv("f.csv", a, "t,Uy,Uz,y,z,Fy,Fz")
    rc, _out, err = run(["estimate", "obs.json", "f.csv", "-o", "e.csv", "--summary", "s.json", "-q"], capsys)
    assert rc == 0, err
    json.loads(rd("s.json"), parse_constant=lambda c: pytest.fail(f"{c} in the summary"))


# --------------------------------------------------------------------------- 4. bounded resources
def test_jobs_is_capped_with_a_note(ws, capsys):
    shutil.copy("good.csv", "b.csv")
    rc, out, err = run(["estimate", "obs.json", "good.csv", "b.csv", "--out-dir", "od", "--jobs", "100000"], capsys)
    assert rc == 0, err
    assert "--jobs 100000 capped at" in out
    assert sorted(os.listdir("od")) == ["b.estimate.csv", "good.estimate.csv"]


def test_jobs_must_be_positive(ws, capsys):
    refused(ws, ["estimate", "obs.json", "good.csv", "--out-dir", "od", "--jobs", "0"], capsys, "--jobs")


def _children(pid: int) -> list[int]:
    out = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(name))
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _tgkill():
    """libc's tgkill(tgid, tid, sig) (glibc >= 2.30), or None."""
    import ctypes

    try:
        return ctypes.CDLL(None, use_errno=True).tgkill
    except (OSError, AttributeError):
        return None


def _send(pid: int, sig: int, to: str) -> None:
    """``sig`` to process ``pid`` ("process": as kill does, the kernel picks the thread, usually the main
    one), to its process group ("group": ``pid`` leads its own session), or to one of its threads other
    than the main one ("thread"), where the kernel may also deliver a signal sent to the process, and
    where Python cannot run the handler."""
    if to == "process":
        os.kill(pid, sig)
        return
    if to == "group":  # as Ctrl-C in a terminal: every process of the command's group, workers included
        os.killpg(os.getpgid(pid), sig)
        return
    others = sorted(int(t) for t in os.listdir(f"/proc/{pid}/task") if int(t) != pid)
    assert others, "the command has no thread besides its main one"
    assert _tgkill()(pid, others[-1], int(sig)) == 0


#: the command as the piezo-uio script runs it, with faulthandler on: SIGABRT makes each of its processes
#: print the stacks of its threads (see _wait_or_abort)
CLI_FH = [CLI[0], "-X", "faulthandler", *CLI[1:]]


def _wait_or_abort(p, timeout: float = 60.0):
    """``p``'s exit code; None if it has not ended within ``timeout`` s: then it and its children are sent
    SIGABRT, so that their thread stacks (CLI_FH) are on stderr for the failure message."""
    try:
        return p.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        for k in _children(p.pid) + [p.pid]:
            os.kill(k, signal.SIGABRT)
        time.sleep(2)
        return None


def _wait_idle(pid: int, quiet: float = 0.5, timeout: float = 60.0) -> None:
    """Until process ``pid`` has used no CPU for ``quiet`` seconds (it has read all there is and waits)."""
    def cpu():
        with open(f"/proc/{pid}/stat") as f:
            return sum(map(int, f.read().rsplit(")", 1)[1].split()[11:13]))  # utime + stime [ticks]

    deadline = time.monotonic() + timeout
    last, since = cpu(), time.monotonic()
    while time.monotonic() < deadline:
        time.sleep(0.05)
        now = cpu()
        if now != last:
            last, since = now, time.monotonic()
        elif time.monotonic() - since >= quiet:
            return
    raise AssertionError(f"process {pid} still busy after {timeout:g} s")


needs_tgkill = pytest.mark.skipif(_tgkill() is None, reason="needs tgkill (glibc >= 2.30) to signal one thread")


def _stalled_logs(names, rows=300_000):
    """FIFOs fed with a header and ``rows`` rows (more than the first block), then held open: the reader
    blocks in the middle of the log, with the outputs' temporary files already created."""
    t = np.arange(rows) * 5e-5
    data = b"t,Uy,Uz,y,z\n" + "\n".join(f"{x:.6f},0.1,0.2,0.3,0.4" for x in t).encode() + b"\n"
    held = []
    for n in names:
        os.mkfifo(n)

    def feed(n):
        f = open(n, "wb")
        held.append(f)
        f.write(data)
        f.flush()

    return data, held, feed


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc to find the worker processes")
# ("thread": the signal lands on a thread of the command other than the main one, as the kernel may
# choose; the command once waited forever then, its main thread blocked on a lock. "group": Ctrl-C in a
# terminal, the workers get SIGINT too. SIGHUP takes the same handler as SIGTERM, and SIGINT sent to the
# process the same path as SIGINT on a thread after the handler: their runs are left to pytest --full)
@pytest.mark.parametrize("sig,code,to", [(signal.SIGTERM, 143, "process"),
                                         pytest.param(signal.SIGHUP, 129, "process", marks=pytest.mark.slow),
                                         pytest.param(signal.SIGINT, 130, "process", marks=pytest.mark.slow),
                                         pytest.param(signal.SIGINT, 130, "thread", marks=needs_tgkill),
                                         (signal.SIGINT, 130, "group")])
def test_signals_stop_the_workers_and_remove_temporary_files(ws, sig, code, to):
    _, held, feed = _stalled_logs(["fa.csv", "fb.csv"])
    p = subprocess.Popen(CLI_FH + ["estimate", "obs.json", "fa.csv", "fb.csv", "--out-dir", "od", "--jobs", "2"],
                         stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, start_new_session=(to == "group"))
    kids = []
    try:
        feeders = [threading.Thread(target=feed, args=(n,)) for n in ("fa.csv", "fb.csv")]
        for th in feeders:
            th.start()
        for th in feeders:
            th.join(timeout=60)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # both workers have their temporary output open
            if os.path.isdir("od") and len([n for n in os.listdir("od") if n.endswith(".tmp")]) == 2:
                break
            time.sleep(0.1)
        assert len([n for n in os.listdir("od") if n.endswith(".tmp")]) == 2
        kids = _children(p.pid)
        _send(p.pid, sig, to)
        rc = _wait_or_abort(p)
    finally:
        if p.poll() is None:
            p.kill()
            for k in kids:  # (they hold the stderr pipe open)
                if _alive(k):
                    os.kill(k, signal.SIGKILL)
        for f in held:
            f.close()
    err = p.stderr.read().decode()
    assert rc is not None, f"the command did not end within 60 s of signal {int(sig)}; its stacks:\n{err}"
    p.stderr.close()
    assert rc == code, err
    assert_one_line_error(err, "interrupted")
    assert os.listdir("od") == []  # no temporary file left, no partial output
    time.sleep(0.5)
    assert not [k for k in kids if _alive(k)], "a worker is still running"


def _estimate_from_stdin(data: bytes, cli=CLI_FH):
    """``estimate obs.json - -o out.csv -q`` fed ``data`` on stdin (left open), once its output's temporary
    file exists."""
    p = subprocess.Popen(cli + ["estimate", "obs.json", "-", "-o", "out.csv", "-q"], stdin=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    p.stdin.write(data)
    p.stdin.flush()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not [n for n in os.listdir(".") if n.endswith(".tmp")]:
        time.sleep(0.1)
    return p


# ("process" takes the same path as "thread" once the handler has run: pytest --full)
@pytest.mark.parametrize("to", [pytest.param("process", marks=pytest.mark.slow),
                                pytest.param("thread", marks=needs_tgkill)])
def test_sigterm_during_a_stalled_stdin_log_cleans_up(ws, to):
    data, _, _ = _stalled_logs([])
    p = _estimate_from_stdin(data)
    try:
        assert [n for n in os.listdir(".") if n.endswith(".tmp")]
        _wait_idle(p.pid)  # every row read: the reader blocks on the open, silent pipe
        _send(p.pid, signal.SIGTERM, to)
        rc = _wait_or_abort(p)
    finally:
        if p.poll() is None:
            p.kill()
        p.stdin.close()
        err = p.stderr.read().decode()
        p.stderr.close()
    assert rc is not None, f"the command did not end within 60 s of SIGTERM; its stacks:\n{err}"
    assert rc == 143
    assert_one_line_error(err, "interrupted")
    assert not os.path.exists("out.csv")
    no_temp_files(ws)


def test_a_signal_ignored_at_start_stays_ignored(ws):
    """Started with SIGHUP ignored (as ``nohup`` starts it), the command does not stop on SIGHUP (the
    terminal closing): it reads its log to the end and writes the estimate."""
    data, _, _ = _stalled_logs([])
    code = "import signal; signal.signal(signal.SIGHUP, signal.SIG_IGN); " + CLI[2]  # (what nohup does)
    p = _estimate_from_stdin(data, [CLI[0], "-X", "faulthandler", "-c", code])
    try:
        os.kill(p.pid, signal.SIGHUP)
        time.sleep(0.5)
        assert p.poll() is None, "the command stopped on SIGHUP"
        p.stdin.close()  # the end of the log
        rc = _wait_or_abort(p)
    finally:
        if p.poll() is None:
            p.kill()
        if not p.stdin.closed:
            p.stdin.close()
        err = p.stderr.read().decode()
        p.stderr.close()
    assert rc is not None, f"the command did not end within 60 s of the end of its log; its stacks:\n{err}"
    assert rc == 0, err
    with open("out.csv") as f:
        assert sum(1 for line in f if line[:1].isdigit()) == data.count(b"\n") - 1  # every row estimated


# MAT v5 files, written by hand (level 5 format): a compressed matrix element per variable
def _mat_element(name: str, dims, data: bytes, mi_type=9, mx_class=6) -> bytes:
    def sub(typ, payload):
        return struct.pack("<II", typ, len(payload)) + payload + b"\0" * (-len(payload) % 8)

    body = sub(6, struct.pack("<II", mx_class, 0)) + sub(5, struct.pack(f"<{len(dims)}i", *dims)) + \
        sub(1, name.encode()) + sub(mi_type, data)
    return struct.pack("<II", 14, len(body)) + body


def _mat_file(path, elements, compressed=True):
    with open(path, "wb") as f:
        f.write(b"MATLAB 5.0 MAT-file, hostile test".ljust(116) + b"\0" * 8 + struct.pack("<H", 0x0100) + b"IM")
        for el in elements:
            if compressed:
                z = zlib.compress(el, 1)
                f.write(struct.pack("<II", 15, len(z)) + z)
            else:
                f.write(el)


def _good_mat_elements(n=2000):
    a = log_arrays(n)
    return [_mat_element(name, (n, 1), a[:, j].astype("<f8").tobytes()) for j, name in
            enumerate(["t", "Uy", "Uz", "y", "z"])]


def test_mat_v5_with_a_1gb_bomb_variable_is_read_within_bounded_memory(ws):
    """A variable that is not a log column inflating to 1 GiB from ~1 MB is skipped without inflating it."""
    n_bomb = (1 << 30) // 8
    header = _mat_element("junk", (n_bomb, 1), b"")[:-8]  # the data tag is written with its real size
    zc = zlib.compressobj(1)
    parts = [zc.compress(header + struct.pack("<II", 9, n_bomb * 8))]
    block = b"\0" * (16 << 20)
    for _ in range((n_bomb * 8) // len(block)):
        parts.append(zc.compress(block))
    parts.append(zc.flush())
    z = b"".join(parts)
    assert len(z) < 8 << 20
    good = _good_mat_elements()
    with open("bomb.mat", "wb") as f:
        f.write(b"MATLAB 5.0 MAT-file, hostile test".ljust(116) + b"\0" * 8 + struct.pack("<H", 0x0100) + b"IM")
        f.write(struct.pack("<II", 15, len(z)) + z)
        for el in good:
            zz = zlib.compress(el, 1)
            f.write(struct.pack("<II", 15, len(zz)) + zz)
    # measured in a child process: its peak resident memory (VmHWM: ru_maxrss would include this process's,
    # which Linux carries over the fork and exec)
    if not os.path.exists("/proc/self/status"):
        pytest.skip("needs /proc/self/status for the peak memory")
    code = ("from piezo_uio.logs import read_log; c = read_log('bomb.mat'); "
            "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1]; "
            "print(len(c), hwm)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=300)
    assert res.returncode == 0, res.stderr
    n, maxrss_kb = (int(v) for v in res.stdout.split())
    assert n == 2000
    # 400 MB: the interpreter with numpy / scipy is ~100 MB; inflating the bomb would take > 1 GB
    assert maxrss_kb < 400_000, maxrss_kb


def test_mat_v5_variables_larger_than_the_cap_or_inflating_beyond_their_size_are_refused(ws, capsys):
    good = _good_mat_elements()
    # declared as 2^28 doubles (2 GiB), data of a few bytes: refused from its header, before inflating
    big = _mat_element("y", ((MAT5_MAX_BYTES // 8) + 1, 1), b"\0" * 8)
    _mat_file("big.mat", [good[0], good[1], good[2], big, good[4]])
    refused(ws, ["estimate", "obs.json", "big.mat", "-o", "e.csv"], capsys, "big.mat", "'y'")
    # a compressed stream that inflates further than its element says
    el = good[3]
    z = zlib.compress(el + b"\0" * (1 << 20), 1)
    with open("long.mat", "wb") as f:
        f.write(b"MATLAB 5.0 MAT-file, hostile test".ljust(116) + b"\0" * 8 + struct.pack("<H", 0x0100) + b"IM")
        for e in good[:3]:
            zz = zlib.compress(e, 1)
            f.write(struct.pack("<II", 15, len(zz)) + zz)
        f.write(struct.pack("<II", 15, len(z)) + z)
        zz = zlib.compress(good[4], 1)
        f.write(struct.pack("<II", 15, len(zz)) + zz)
    refused(ws, ["estimate", "obs.json", "long.mat", "-o", "e.csv"], capsys, "long.mat", "beyond")
    # the same file without the extra bytes is fine
    _mat_file("ok.mat", good)
    rc, _o, err = run(["estimate", "obs.json", "ok.mat", "-o", "e.csv", "-q"], capsys)
    assert rc == 0, err


# ------------------------------------------------------------------- 5. linear time, line length cap
def test_nul_tail_is_refused_at_its_line(ws, capsys):
    shutil.copy("good.csv", "nul.csv")
    with open("nul.csv", "ab") as f:
        f.write(b"\0" * (8 << 20))  # a preallocated log that was not finished (tools/bench_hostile.py: 2 GB)
    err = refused(ws, ["estimate", "obs.json", "nul.csv", "-o", "e.csv"], capsys, "nul.csv", "line 2002")
    assert "NUL" in err


def test_cr_only_file_is_refused_with_the_reason(ws, capsys):
    with open("cr.csv", "wb") as f:
        f.write(b"t,Uy,Uz,y,z\r" + b"0,0,0,0,0\r" * 300_000)
    err = refused(ws, ["estimate", "obs.json", "cr.csv", "-o", "e.csv"], capsys, "cr.csv", "line 1")
    assert "CR only" in err


def test_dev_zero_as_a_log_ends(ws, capsys):
    os.symlink("/dev/zero", "zero.csv")
    refused(ws, ["estimate", "obs.json", "zero.csv", "-o", "e.csv"], capsys, "zero.csv", "line 1")
    refused(ws, ["estimate", "obs.json", "/dev/zero", "-o", "e.csv"], capsys, "/dev/zero")


def test_line_length_cap_is_exact(ws, capsys):
    a = log_arrays(20)
    write_csv("ok.csv", a)
    text = rd("ok.csv").split("\n")
    # a comment line of exactly the cap (without its newline) is accepted, one byte more is refused
    text.insert(5, "#" + "x" * (MAX_LINE_BYTES - 1))
    wr("cap.csv", "\n".join(text))
    rc, _o, err = run(["estimate", "obs.json", "cap.csv", "-o", "e.csv", "-q"], capsys)
    assert rc == 0, err
    text[5] += "x"
    wr("over.csv", "\n".join(text))
    refused(ws, ["estimate", "obs.json", "over.csv", "-o", "e2.csv"], capsys, "over.csv", "line 6")


# ------------------------------------------------------------------------ 6. export-header injection
def test_export_header_emits_no_text_from_the_file(ws, capsys):
    d = json.loads(rd("obs.json"))
    d["gains"]["evil\n#error from a key"] = 1.0
    d["gains"]["feedback"] = "raw\nint injected_function() { return 1; }"
    d["gains"]["trail"] = "x\\"
    name = "evil\n#error from a name.json"
    with open(name, "w") as f:
        json.dump(d, f)
    bad = dict(d, gains=dict(d["gains"], note=["a\n#error from a list"]))
    wr("list.json", json.dumps(bad))  # a list of strings is no gain: refused on one line
    refused(ws, ["export-header", "list.json", "-o", "l.hpp"], capsys, "list.json", "gains.note")
    wr(name + "x", json.dumps(bad))  # a file name with a line break: still one line on stderr
    refused(ws, ["export-header", name + "x", "-o", "l.hpp"], capsys, "evil\\n#error")
    # (the string gain "feedback" is used by the reference observer only; the runtime loads)
    rc, _o, err = run(["export-header", name, "-o", "evil.hpp", "--scalar", "double"], capsys)
    assert rc == 0, err
    text = rd("evil.hpp")
    for bad in ("#error", "injected_function", "from a", "\\\n"):
        assert bad not in text
    if shutil.which("g++") is None:
        pytest.skip("no C++ compiler to compile the header")
    with open("use.cpp", "w") as f:
        f.write('#include "evil.hpp"\nint main() { return piezo_uio_params::kNw > 0 && '
                'piezo_uio_params::kAo[0] == piezo_uio_params::kAo[0] ? 0 : 1; }\n')
    res = subprocess.run(["g++", "-std=c++17", "-Wall", "-Werror", "-o", "use", "use.cpp"], capture_output=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr.decode()
    assert subprocess.run(["./use"]).returncode == 0


@pytest.mark.slow  # (a ~6 s build, pytest --full; the injection itself: the test above, without Eigen)
def test_header_from_a_hostile_file_compiles_with_the_runtime(ws, capsys):
    """The exported header configures the C++ observer (needs Eigen: the cmeel-eigen wheel)."""
    import sysconfig

    if shutil.which("g++") is None:
        pytest.skip("no C++ compiler")
    eigen = None
    for base in [sysconfig.get_paths()["purelib"], *sys.path]:
        cand = os.path.join(base, "cmeel.prefix", "include", "eigen3")
        if os.path.isdir(cand):
            eigen = cand
            break
    if eigen is None and os.path.isdir("/usr/include/eigen3"):
        eigen = "/usr/include/eigen3"
    if eigen is None:
        pytest.skip("no Eigen headers (pip install cmeel-eigen)")
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # (this file is in python_tests/)
    inc = os.path.join(repo, "cpp", "include")
    if not os.path.isfile(os.path.join(inc, "piezo_uio", "exported_observer.hpp")):
        pytest.skip("cpp/include not found next to python_tests/")
    d = json.loads(rd("obs.json"))
    d["gains"]["x\n#error boom"] = [1.0]
    wr("h.json", json.dumps(d))
    rc, _o, err = run(["export-header", "h.json", "-o", "observer_params.hpp"], capsys)
    assert rc == 0, err
    with open("use.cpp", "w") as f:
        f.write("#include <piezo_uio/exported_observer.hpp>\nint main() { piezo_uio::ExportedObserver<true> o; "
                "return o.configure() == piezo_uio::ConfigStatus::Ok ? 0 : 1; }\n")
    res = subprocess.run(["g++", "-std=c++17", "-O0", f"-I{eigen}", f"-I{inc}", "-I.",
                          '-DPIEZO_UIO_PARAMS_HEADER="observer_params.hpp"', "-o", "use", "use.cpp"],
                         capture_output=True, timeout=600)
    assert res.returncode == 0, res.stderr.decode()[:2000]
    assert subprocess.run(["./use"]).returncode == 0


# ------------------------------------------------------------------------------- 7. no tracebacks
def _mutated_observer(ws, name, fn):
    d = json.loads(rd(ws / "obs.json"))
    fn(d)
    (ws / name).write_text(json.dumps(d))
    return name


@pytest.mark.parametrize("text", [
    '{"format": "piezo_uio.model", "version": 1, "sample_time": ' + "9" * 5000 + "}",
    "[" * 100_000 + "]" * 100_000,
    '{"a": ' * 100_000 + "1" + "}" * 100_000,
    "\xff\xfe not utf-8",
])
@pytest.mark.parametrize("command", ["design", "estimate", "export-header"])
def test_hostile_json_is_one_line(ws, capsys, text, command):
    with open("bad.json", "wb") as f:
        f.write(text.encode("latin1"))
    args = {"design": ["design", "bad.json", "-o", "o.json"],
            "estimate": ["estimate", "bad.json", "good.csv", "-o", "e.csv"],
            "export-header": ["export-header", "bad.json", "-o", "o.hpp"]}[command]
    refused(ws, args, capsys, "bad.json")


@pytest.mark.parametrize("key,value", [
    ("Ao", [[1.0, 2.0], [3.0]]), ("Ao", "abc"), ("Co", "abc"), ("Co", [["a", "b"]]), ("Co", 5),
    ("Bo", [[1.0, "x"]]), ("Dp", {"a": 1}), ("Cp", [[1.0, [2.0]]]),
])
def test_ragged_or_string_runtime_matrices_are_one_line(ws, capsys, key, value):
    name = _mutated_observer(ws, "m.json", lambda d: d["runtime"].__setitem__(key, value))
    refused(ws, ["estimate", name, "good.csv", "-o", "e.csv"], capsys, "m.json", key)
    refused(ws, ["export-header", name, "-o", "e.hpp"], capsys, "m.json", key)


@pytest.mark.parametrize("num,den", [([1.0], [1.0, 1e200, 1e300]), ([1.0], [1e-300, 1.0, 1.0]),
                                     ([1e300], [1.0, 1e-300, 1e300])])
def test_extreme_transfer_coefficients_are_one_line(ws, capsys, num, den):
    m = json.loads(rd("model.json"))
    m["dynamics"]["yy"] = {"num": num, "den": den}
    wr("m.json", json.dumps(m))
    refused(ws, ["design", "m.json", "-o", "o.json"], capsys, "m.json", "dynamics.yy")
    refused(ws, ["simulate", "m.json", "good.csv", "-o", "o.csv"], capsys, "m.json", "dynamics.yy")
    refused(ws, ["estimate", "m.json", "good.csv", "-o", "o.csv"], capsys, "m.json", "dynamics.yy")


def test_extreme_sample_time_is_one_line(ws, capsys):
    m = json.loads(rd("model.json"))
    m["sample_time"] = 1e308
    wr("m.json", json.dumps(m))
    refused(ws, ["design", "m.json", "-o", "o.json"], capsys, "m.json")


def test_hdf5_0d_and_empty_datasets_are_one_line(ws, capsys):
    h5py = pytest.importorskip("h5py")
    with h5py.File("zero.mat", "w", userblock_size=512) as f:
        for k in ["t", "Uy", "Uz", "y", "z"]:
            f[k] = np.float64(1.0)
    with h5py.File("empty.mat", "w", userblock_size=512) as f:
        for k in ["t", "Uy", "Uz", "y", "z"]:
            f.create_dataset(k, data=h5py.Empty("f8"))
    refused(ws, ["estimate", "obs.json", "zero.mat", "-o", "e.csv"], capsys, "zero.mat", "scalar")
    refused(ws, ["estimate", "obs.json", "empty.mat", "-o", "e.csv"], capsys, "empty.mat", "empty")


# ------------------------------------------------------------------------------------- 8. smaller
def test_full_width_digits_are_not_numbers(ws, capsys):
    wr("fw.csv", "t,Uy,Uz,y,z\n0,0,0,0,0\n0.00005,0,0,\uff11\uff12,0\n")
    refused(ws, ["estimate", "obs.json", "fw.csv", "-o", "e.csv"], capsys, "fw.csv", "line 3", "column y")


def test_one_column_for_two_roles_is_refused(ws, capsys):
    refused(ws, ["estimate", "obs.json", "good.csv", "-o", "e.csv", "--columns", "y=z"], capsys, "good.csv", "'z'")


def test_output_format_follows_the_extension(ws, capsys):
    rc, _o, err = run(["simulate", "paper", "good.csv", "-o", "sim.npy", "-q"], capsys)
    assert rc == 0, err
    a = np.load("sim.npy")  # a real .npy: the binary log format (t, Uy, Uz, y, z, Fy, Fz)
    assert a.shape == (2000, 7)
    rc, _o, err = run(["simulate", "paper", "good.csv", "-o", "sim.csv", "-q"], capsys)
    c = np.genfromtxt("sim.csv", delimiter=",", names=True)
    np.testing.assert_allclose(a[:, 3], c["y"], rtol=1e-12, atol=1e-12)  # (CSV: shortest round-trip text)
    rc, _o, err = run(["estimate", "sim.npy", "sim.npy", "-o", "e.npy", "-q"], capsys)  # a model is not a log
    assert rc != 0


@pytest.mark.parametrize("args,name", [
    (["simulate", "paper", "good.csv", "-o", "x.xyz"], "x.xyz"),
    (["simulate", "paper", "good.csv", "-o", "x.npz"], "x.npz"),
    (["estimate", "obs.json", "good.csv", "-o", "x.xlsx"], "x.xlsx"),
    (["estimate", "obs.json", "good.csv", "-o", "e.csv", "--summary", "s.txt"], "s.txt"),
    (["estimate", "obs.json", "good.csv", "-o", "e.csv", "--plot", "p.jpg2"], "p.jpg2"),
    (["design", "paper", "-o", "o.yaml"], "o.yaml"),
    (["export-header", "obs.json", "-o", "o.txt"], "o.txt"),
    (["estimate", "obs.json", "good.csv", "-o", "e"], "'(none)'"),
])
def test_unknown_output_extensions_are_refused(ws, capsys, args, name):
    refused(ws, args, capsys, name)


def test_plot_format_follows_the_extension(ws, capsys):
    rc, _o, err = run(["estimate", "obs.json", "good.csv", "-o", "e.csv", "--plot", "p.pdf", "--summary",
                       "/dev/null", "-q"], capsys)
    assert rc == 0, err
    assert rd("p.pdf", "rb").startswith(b"%PDF")
    rc, _o, err = run(["estimate", "obs.json", "good.csv", "-o", "e.csv", "--plot", "p.svg", "-q"], capsys)
    assert rc == 0, err
    assert b"<svg" in rd("p.svg", "rb")[:2000]
    rc, _o, err = run(["estimate", "obs.json", "good.csv", "-o", "/dev/null", "--plot", "/dev/null", "-q"], capsys)
    assert rc == 0, err
    assert stat.S_ISCHR(os.lstat("/dev/null").st_mode)
    refused(ws, ["estimate", "obs.json", "good.csv", "-o", "e.csv", "--plot", "-"], capsys, "--plot")


def test_output_and_out_dir_together_are_refused(ws, capsys):
    refused(ws, ["estimate", "obs.json", "good.csv", "-o", "e.csv", "--out-dir", "d"], capsys, "--out-dir")


def test_disk_full_names_the_file(ws, capsys):
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    refused(ws, ["design", "paper", "-o", "/dev/full"], capsys, "/dev/full", "No space left on device")
    refused(ws, ["estimate", "obs.json", "good.csv", "-o", "/dev/full"], capsys, "/dev/full", "No space left")


def test_disk_full_while_writing_a_plot_or_a_file_names_it(ws, monkeypatch):
    import errno

    from piezo_uio import plots
    from piezo_uio.errors import PiezoUIOError
    from piezo_uio.files.atomic import AtomicWriter

    with pytest.raises(PiezoUIOError, match=r"x\.json: cannot save: No space left on device"):
        with AtomicWriter("x.json", "w", verb="save"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    import matplotlib.figure

    def full(self, *a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", full)
    t = np.arange(10) * 1.0
    with pytest.raises(PiezoUIOError, match=r"p\.png: cannot write: No space left on device"):
        plots.save_estimate_plot("p.png", t, np.zeros((10, 2)), np.zeros((10, 2)), np.zeros((10, 2)), None)
    no_temp_files(ws)
    assert not os.path.exists("x.json") and not os.path.exists("p.png")


def test_complex_input_to_plant_simulate_is_refused():
    from piezo_uio.errors import PiezoUIOError
    from piezo_uio.model.loader import load_model
    from piezo_uio.runtime.plant import Plant

    plant = Plant(load_model("paper"))
    U = np.zeros((10, 2), dtype=complex)
    U[3, 0] = 1 + 2j
    with pytest.raises(PiezoUIOError, match="complex"):
        plant.simulate(U)
    with pytest.raises(PiezoUIOError, match="F: complex"):
        plant.simulate(np.zeros((10, 2)), np.zeros((10, 2), dtype=complex))
    with pytest.raises(PiezoUIOError, match="U: expected real numbers"):
        plant.simulate(np.array([["a", "b"]]))
