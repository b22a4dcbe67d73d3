"""The shared atomic writer (model, observer, header, plot and log outputs all go through it)."""

import os
import stat

import pytest

from piezo_uio.errors import ModelError, PiezoUIOError
from piezo_uio.files.atomic import AtomicWriter


def test_written_file_gets_the_usual_permissions(tmp_path):
    umask = os.umask(0)
    os.umask(umask)
    with AtomicWriter(tmp_path / "a.txt") as f:
        f.write("x\n")
    assert stat.S_IMODE(os.stat(tmp_path / "a.txt").st_mode) == 0o666 & ~umask  # not mkstemp's 0600


def test_failure_inside_the_block_leaves_nothing_and_keeps_the_old_file(tmp_path):
    target = tmp_path / "a.bin"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with AtomicWriter(target, "wb", fsync=True) as f:
            f.write(b"new")
            raise RuntimeError("boom")
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["a.bin"]


def test_os_errors_become_the_given_error_class(tmp_path):
    with pytest.raises(ModelError, match=r"x\.json: cannot save: "):
        with AtomicWriter(tmp_path / "missing" / "x.json", error=ModelError, verb="save"):
            pass
    with pytest.raises(PiezoUIOError, match="cannot write"):
        with AtomicWriter(tmp_path / "missing" / "y.txt"):
            pass
    with pytest.raises(ValueError, match="mode"):
        AtomicWriter(tmp_path / "z", "a")
