"""Hostile output paths, second round: a path through a folder that does not exist (``missing/../x``),
absolute or through a symbolic link to a missing folder, must never reach an input; an existing output
keeps its permissions; temporary files never go into a special file's folder.

Each case asserts what test_hostile.py asserts: the exit code, one line on stderr naming the path, no
traceback, the work folder unchanged (inputs byte-identical, nothing created, nothing left behind).
"""

from __future__ import annotations

import os
import stat
import tempfile

import pytest

import test_hostile as hostile
from piezo_uio.errors import PiezoUIOError

obs_file, ws = hostile.obs_file, hostile.ws  # the shared fixtures: the paper's observer, the work folder
refused, run = hostile.refused, hostile.run


#: (command line, the name the error must hold): every output option through a missing folder back onto
#: an input of the command ({ws}: the work folder, for the absolute spelling)
THROUGH_MISSING = [
    (["estimate", "obs.json", "good.csv", "-o", "missing/../good.csv"], "missing"),
    (["estimate", "obs.json", "good.csv", "-o", "{ws}/missing/../good.csv"], "missing"),
    (["estimate", "obs.json", "good.csv", "-o", "missing/a/../../good.csv"], "missing"),
    (["estimate", "obs.json", "good.csv", "-o", "e.csv", "--summary", "missing/../obs.json"], "--summary"),
    (["estimate", "obs.json", "good.csv", "-o", "e.csv", "--plot", "missing/../p.png"], "--plot"),
    (["estimate", "obs.json", "good.csv", "-o", "missing/../good.csv", "--smooth"], "missing"),
    (["estimate", "obs.json", "good.csv", "--out-dir", "missing/..", "--smooth"], "--out-dir"),
    (["estimate", "obs.json", "good.csv", "--out-dir", "missing/.."], "--out-dir"),
    (["simulate", "model.json", "good.csv", "-o", "missing/../good.csv"], "missing"),
    (["design", "model.json", "-o", "missing/../model.json"], "missing"),
    (["export-header", "obs.json", "-o", "missing/../h.hpp"], "missing"),
    (["estimate", "obs.json", "good.csv", "-o", "lnk/../good.csv"], "lnk"),
    (["estimate", "obs.json", "good.csv", "-o", "dangling.csv"], "dangling.csv"),
    (["design", "model.json", "-o", "dangling.json"], "dangling.json"),
]


@pytest.mark.parametrize("args,name", THROUGH_MISSING)
def test_a_path_through_a_missing_folder_never_reaches_an_input(ws, capsys, args, name):
    os.symlink("missing", "lnk")  # a link to a folder that does not exist
    os.symlink("missing/../good.csv", "dangling.csv")  # the kernel cannot follow it: not good.csv
    os.symlink("missing/../model.json", "dangling.json")
    (ws / "good.estimate.csv").write_text("an earlier result\n")
    (ws / "h.hpp").write_text("// the user's header\n")
    refused(ws, [a.replace("{ws}", str(ws)) for a in args] + ["-q"], capsys, name)


def test_an_out_dir_of_new_folders_is_still_created(ws, capsys):
    rc, _out, err = run(["estimate", "obs.json", "good.csv", "--out-dir", "new/deeper", "-q"], capsys)
    assert rc == 0, err
    assert os.path.isfile("new/deeper/good.estimate.csv")


def test_write_target_resolves_as_the_kernel(ws):
    from piezo_uio.files.atomic import write_target

    os.mkdir("d")
    os.symlink("d", "ld")
    os.symlink("d/new.csv", "to_new.csv")  # dangling, into an existing folder: the write creates d/new.csv
    assert write_target("ld/../good.csv") == os.path.realpath("good.csv")
    assert write_target("to_new.csv") == os.path.join(os.path.realpath("d"), "new.csv")
    assert write_target("x/y/z.csv", make_dirs=True) == os.path.join(str(ws.resolve()), "x", "y", "z.csv")
    os.symlink("loop1", "loop2")
    os.symlink("loop2", "loop1")
    for bad in ["missing/../good.csv", "good.csv/", "ld/..", "loop1"]:
        with pytest.raises(PiezoUIOError):
            write_target(bad)
    with pytest.raises(PiezoUIOError, match="missing directory"):
        write_target("x/../y.csv", make_dirs=True)


@pytest.mark.parametrize("args,out", [
    (["estimate", "obs.json", "good.csv", "-o", "e.csv"], "e.csv"),
    (["estimate", "obs.json", "good.csv", "-o", "e.csv", "--smooth"], "e.csv"),
    (["estimate", "obs.json", "good.csv", "-o", "e.csv", "--summary", "s.json"], "s.json"),
    (["simulate", "model.json", "good.csv", "-o", "e.csv"], "e.csv"),
    (["design", "model.json", "-o", "o2.json"], "o2.json"),
    (["export-header", "obs.json", "-o", "h.hpp"], "h.hpp"),
])
def test_an_existing_output_keeps_its_permissions(ws, capsys, args, out):
    (ws / out).write_text("old\n")
    os.chmod(out, 0o600)
    rc, _o, err = run(args + ["-q"], capsys)
    assert rc == 0, err
    assert (ws / out).read_text() != "old\n"
    assert stat.S_IMODE(os.stat(out).st_mode) == 0o600


def test_a_new_output_gets_the_usual_permissions(ws, capsys):
    umask = os.umask(0o022)
    try:
        assert run(["estimate", "obs.json", "good.csv", "-o", "e.csv", "-q"], capsys)[0] == 0
    finally:
        os.umask(umask)
    assert stat.S_IMODE(os.stat("e.csv").st_mode) == 0o644


def test_the_smoothers_store_never_goes_into_a_special_files_folder(ws, capsys, monkeypatch):
    folders = []
    real = tempfile.mkstemp

    def spy(*a, **kw):
        folders.append(kw.get("dir"))
        return real(*a, **kw)

    monkeypatch.setattr(tempfile, "mkstemp", spy)
    rc, _o, err = run(["estimate", "obs.json", "good.csv", "-o", os.devnull, "--smooth", "-q"], capsys)
    assert rc == 0, err
    assert folders and all(d is None for d in folders), folders  # the temporary folder, not /dev


@pytest.mark.parametrize("smooth", [[], ["--smooth"]])
@pytest.mark.parametrize("failing", ["summary", "plot"])
def test_a_summary_or_plot_failing_on_a_full_disk_leaves_nothing_new(ws, capsys, monkeypatch, smooth, failing):
    import errno

    import matplotlib.figure

    from piezo_uio.files import atomic

    def full(*a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    if failing == "plot":
        monkeypatch.setattr(matplotlib.figure.Figure, "savefig", full)
    else:
        real_enter = atomic.AtomicWriter.__enter__

        def enter(self):
            f = real_enter(self)
            if self.path.endswith(".json"):
                f.write = full
            return f

        monkeypatch.setattr(atomic.AtomicWriter, "__enter__", enter)
    refused(ws, ["estimate", "obs.json", "good.csv", "-o", "e.csv", "--summary", "s.json", "--plot", "p.png"]
            + smooth + ["-q"], capsys, "No space left on device")
    # an output that existed before keeps the (complete) new content: it cannot be put back, nor is it wrong
    (ws / "e.csv").write_text("old\n")
    rc, _o, err = run(["estimate", "obs.json", "good.csv", "-o", "e.csv", "--summary", "s.json", "--plot",
                       "p.png"] + smooth + ["-q"], capsys)
    assert rc == 1 and os.path.isfile("e.csv") and not os.path.exists("p.png") and not os.path.exists("s.json")


def _disk_full_for(monkeypatch, *names):
    """os.write / os.pwrite fail with ENOSPC on a file whose name starts with one of ``names`` (its
    temporary file included): a disk that is full from that output on."""
    import errno

    def full_for(real):
        def write(fd, *a, **k):
            try:
                target = os.readlink(f"/proc/self/fd/{fd}")
            except OSError:
                target = ""
            if os.path.basename(target).lstrip(".").startswith(names):  # (the output or its temporary file)
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return real(fd, *a, **k)
        return write

    monkeypatch.setattr(os, "write", full_for(os.write))
    monkeypatch.setattr(os, "pwrite", full_for(os.pwrite))


@pytest.mark.parametrize("jobs", ["1", "2"])
@pytest.mark.parametrize("full_from", [["b."], ["b.", "c."]], ids=["one log", "from the second log on"])
def test_several_logs_on_a_full_disk_keep_the_done_ones_and_leave_nothing_of_the_failing(ws, capsys, monkeypatch,
                                                                                         jobs, full_from):
    # per log all or nothing: each log's output is complete (renamed into place) or absent; the logs done
    # stay valid, the failing ones are named, nothing half-written is left (docs/robustness.md)
    if not os.path.isdir("/proc/self/fd"):
        pytest.skip("no /proc/self/fd")
    import shutil

    for name in ("a", "b", "c"):
        shutil.copy("good.csv", f"{name}.csv")
    rc, _o, err = run(["estimate", "obs.json", "a.csv", "b.csv", "c.csv", "--out-dir", "ref", "-q"], capsys)
    assert rc == 0, err
    _disk_full_for(monkeypatch, *full_from)
    rc, _o, err = run(["estimate", "obs.json", "a.csv", "b.csv", "c.csv", "--out-dir", "out", "--jobs", jobs, "-q"],
                      capsys)
    assert rc == 1
    assert "Traceback" not in err and "No space left on device" in err
    for name in ("a", "b", "c"):
        out = f"out/{name}.estimate.csv"
        if any(n == f"{name}." for n in full_from):
            assert not os.path.exists(out) and f"{name}.estimate.csv" in err
        else:
            assert hostile.rd(out) == hostile.rd(f"ref/{name}.estimate.csv")
    assert not [n for n in os.listdir("out") if n.endswith(".tmp")]


def test_several_logs_on_a_disk_full_from_the_start_leave_no_folder(ws, capsys, monkeypatch):
    if not os.path.isdir("/proc/self/fd"):
        pytest.skip("no /proc/self/fd")
    import shutil

    for name in ("a", "b"):
        shutil.copy("good.csv", f"{name}.csv")
    _disk_full_for(monkeypatch, "a.", "b.")
    before = hostile.snapshot(ws)
    rc, _o, err = run(["estimate", "obs.json", "a.csv", "b.csv", "--out-dir", "out", "-q"], capsys)
    assert rc == 1 and "No space left on device" in err
    assert hostile.snapshot(ws) == before  # (the folder it created, empty, is removed again)


def test_several_logs_whose_plot_fails_on_a_full_disk_keep_the_done_ones(ws, capsys, monkeypatch):
    if not os.path.isdir("/proc/self/fd"):
        pytest.skip("no /proc/self/fd")
    import errno
    import shutil

    import matplotlib.figure

    real = matplotlib.figure.Figure.savefig

    def savefig(self, fname, *a, **k):
        name = os.readlink(f"/proc/self/fd/{fname.fileno()}") if hasattr(fname, "fileno") else str(fname)
        if "-b." in os.path.basename(name):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, fname, *a, **k)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    for name in ("a", "b", "c"):
        shutil.copy("good.csv", f"{name}.csv")
    rc, _o, err = run(["estimate", "obs.json", "a.csv", "b.csv", "c.csv", "--out-dir", "out", "--plot", "p.png",
                       "-q"], capsys)
    assert rc == 1 and "No space left on device" in err and "Traceback" not in err
    left = sorted(os.listdir("out"))
    assert "b.estimate.csv" not in left and not [n for n in left if n.endswith(".tmp")], left
    assert {"a.estimate.csv", "c.estimate.csv"} <= set(left), left
    assert not [n for n in os.listdir(".") if n.endswith(".tmp") or (n.startswith("p") and "b" in n)]
