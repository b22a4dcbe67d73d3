"""Output paths of the command-line tool, checked before anything is written.

* :func:`output_format`: the format of an output chosen by its extension (``-`` is standard output);
  an unknown extension is refused (a ``.npy`` never receives CSV text).
* :func:`check_paths`: no output is one of the inputs or another output: the *same file*, not just the
  same string (``os.stat`` device and inode for existing files, which catches hard links, symbolic
  links and ``./`` spellings; for names that do not exist yet, the path the write will create,
  resolved as the kernel resolves it (:func:`~piezo_uio.files.atomic.write_target`: a folder that does
  not exist cannot be gone through with ``..``, a dangling link leads to its target). Every command
  calls it with every path it will read and write, generated names included, before it does any work.
"""

from __future__ import annotations

import os
from typing import Iterable, Mapping, Sequence

from piezo_uio.errors import PiezoUIOError
from piezo_uio.files.atomic import STDOUT, write_target

__all__ = ["output_format", "check_paths", "check_writable", "FORMATS", "DIR_OPTIONS"]

#: The outputs generated inside a folder that the command creates (``--out-dir``; ``--report`` is
#: identify's old spelling of it): their missing folders are allowed (not gone through with ``..``).
DIR_OPTIONS = frozenset({"--out-dir", "--report"})

#: Extensions (lower case) accepted for each kind of output, and the format each one means.
FORMATS: Mapping[str, Mapping[str, str]] = {
    "table": {".csv": "csv", ".txt": "csv", ".dat": "csv", ".npy": "npy", ".mat": "mat", ".parquet": "parquet"},
    "json": {".json": "json"},
    "header": {".h": "header", ".hpp": "header", ".hh": "header", ".hxx": "header"},
    "fmu": {".fmu": "fmu"},
    "plot": {".png": "png", ".pdf": "pdf", ".svg": "svg"},
}
_STDOUT_FORMAT = {"table": "csv", "json": "json", "header": "header"}


def output_format(path: str | os.PathLike[str], kind: str, option: str = "-o") -> str:
    """The format of output ``path`` of ``kind`` (a key of :data:`FORMATS`) by its extension; ``-``
    (standard output) gives the kind's text format. PiezoUIOError naming the option and the path for
    an unknown extension or ``-`` where it cannot be written (a plot)."""
    p = os.fspath(path)
    table = FORMATS[kind]
    if p == STDOUT:
        if kind not in _STDOUT_FORMAT:
            raise PiezoUIOError(f"{option} {p}: this output cannot go to standard output")
        return _STDOUT_FORMAT[kind]
    ext = os.path.splitext(p)[1].lower()
    if ext not in table and _special(p):
        return _STDOUT_FORMAT.get(kind, "png")  # /dev/null, a FIFO: the default format, written through
    if ext not in table:
        known = ", ".join(sorted(table))
        raise PiezoUIOError(f"{option} {p}: unknown output extension {ext or '(none)'!r} (expected {known})")
    return table[ext]


def _special(path: str) -> bool:
    """An existing device or FIFO (links followed)."""
    import stat

    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return stat.S_ISCHR(mode) or stat.S_ISBLK(mode) or stat.S_ISFIFO(mode)


def _identity(path: str, label: str = "") -> tuple:
    """What makes two paths the same file: (device, inode) of an existing file (links followed), else
    the path the write will create (:func:`~piezo_uio.files.atomic.write_target`; PiezoUIOError naming
    the option for a path no write can take)."""
    try:
        st = os.stat(path)
    except OSError:
        try:
            return ("path", write_target(path, make_dirs=label in DIR_OPTIONS))
        except PiezoUIOError as exc:
            raise PiezoUIOError(f"{label} {exc}" if label else str(exc)) from None
    return ("inode", st.st_dev, st.st_ino)


def check_paths(inputs: Iterable[tuple[str, str | os.PathLike[str] | None]],
                outputs: Iterable[tuple[str, str | os.PathLike[str] | None]]) -> None:
    """Refuse (PiezoUIOError) an output that is the same file as an input or as another output.

    ``inputs`` and ``outputs`` are (label, path) pairs (label: the option or argument, e.g. ``"LOG"``,
    ``"--summary"``); None paths are skipped, and so are inputs that name no existing file (the built-in
    model ``paper``). ``-`` as an input is standard input; two outputs on standard output are refused.
    Existing outputs that are devices or FIFOs (``/dev/null``) are written through, not compared (the
    same device may take several outputs).
    """
    import stat

    outputs = list(outputs)
    seen_in: dict[tuple, tuple[str, str]] = {}
    for label, p in inputs:
        if p is None:
            continue
        p = os.fspath(p)
        if p == STDOUT or not os.path.exists(p):
            continue
        seen_in.setdefault(_identity(p), (label, p))
    seen_out: dict[tuple, tuple[str, str]] = {}
    stdout_by: str | None = None
    for label, p in outputs:
        if p is None:
            continue
        p = os.fspath(p)
        if p == STDOUT:
            if stdout_by is not None:
                raise PiezoUIOError(f"{label} {p}: standard output is already the output of {stdout_by}")
            stdout_by = label
            continue
        key = _identity(p, label)
        if key in seen_in:
            ilabel, ip = seen_in[key]
            what = "is the input" if os.path.abspath(ip) == os.path.abspath(p) else "is the same file as the input"
            raise PiezoUIOError(f"{label} {p}: {what} {ilabel} {ip}; refusing to overwrite an input")
        try:
            special = not stat.S_ISREG(os.stat(p).st_mode)
        except OSError:
            special = False
        if special:
            continue
        if key in seen_out:
            olabel, op = seen_out[key]
            raise PiezoUIOError(f"{label} {p}: is the same file as the output {olabel} {op}")
        seen_out[key] = (label, p)
    check_writable(outputs)


def check_writable(outputs: Iterable[tuple[str, str | os.PathLike[str] | None]],
                   make_dirs: bool | None = None) -> None:
    """Refuse (PiezoUIOError naming the option and the path) an output that cannot be written, before
    any work: its folders must exist (or be created by the command: ``make_dirs``, by default the
    options of DIR_OPTIONS) and the deepest one
    that exists must take a new file (a file is created there and removed at once: the test the
    atomic write will pass). ``-``, devices and FIFOs are skipped (written through); None is skipped."""
    import tempfile

    probed: dict[str, str | None] = {}  # folder -> the error, None when writable
    for label, p in outputs:
        if p is None:
            continue
        p = os.fspath(p)
        if p == STDOUT or _special(p):
            continue
        try:
            target = write_target(p, make_dirs=label in DIR_OPTIONS if make_dirs is None else bool(make_dirs))
        except PiezoUIOError as exc:
            raise PiezoUIOError(f"{label} {exc}" if label else str(exc)) from None
        folder = os.path.dirname(target)
        while folder and not os.path.isdir(folder):
            folder = os.path.dirname(folder)
        if folder not in probed:
            try:
                fd, tmp = tempfile.mkstemp(dir=folder or ".", prefix=".piezo-uio-check-")
                os.close(fd)
                os.unlink(tmp)
                probed[folder] = None
            except OSError as exc:
                probed[folder] = exc.strerror or str(exc)
        if probed[folder] is not None:
            raise PiezoUIOError(f"{label + ' ' if label else ''}{p}: cannot write in {folder!r}: {probed[folder]}")


def inputs_of(label: str, paths: Sequence[str | os.PathLike[str] | None] | None) -> list[tuple[str, str]]:
    """(label, path) pairs for :func:`check_paths` from a list of paths."""
    return [(label, os.fspath(p)) for p in (paths or ()) if p is not None]
