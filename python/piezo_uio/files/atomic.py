"""Writing output files safely: nothing half-written is ever left at the target path, special outputs
(``-``, devices, FIFOs, symbolic links) are written through instead of being replaced."""

from __future__ import annotations

import os
import stat
import sys
import tempfile
from typing import IO, Any

from piezo_uio.errors import PiezoUIOError

__all__ = ["AtomicWriter", "STDOUT", "output_kind", "write_target"]

#: The output path that means "standard output" (and, as a log, standard input).
STDOUT = "-"

_MAX_LINKS = 40  # symbolic links followed for one path, as the kernel (ELOOP)


def write_target(path: str | os.PathLike[str], make_dirs: bool = False, verb: str = "write",
                 _links: int = 0) -> str:
    """The absolute path of the file that writing ``path`` replaces, resolved the way the kernel
    resolves it when the file is opened: every folder on the way must exist (``missing/../x.csv`` is
    not ``x.csv``: the kernel cannot go through ``missing``), a symbolic link is followed even when its
    target does not exist yet (it is then the target's path that is checked again).

    ``make_dirs``: the missing folders are created by the command (``--out-dir``): they are allowed,
    but not with ``..`` or ``.`` after a missing one (a path that goes through a folder that does not
    exist and back). PiezoUIOError naming the path for a missing folder, a name that ends in ``/``, too
    many links."""
    p = os.fspath(path)
    if not p or p.endswith(os.sep) or os.path.basename(p) in (".", ".."):
        raise PiezoUIOError(f"{p}: cannot {verb}: not a file name")
    try:
        os.stat(p)
        return os.path.realpath(p)  # it exists: every component exists, so realpath is the kernel's answer
    except FileNotFoundError:
        pass
    except OSError as exc:
        raise PiezoUIOError(f"{p}: cannot {verb}: {exc.strerror or exc}") from None
    if os.path.islink(p):  # a dangling link: its target is created, resolved from the link's folder
        if _links >= _MAX_LINKS:
            raise PiezoUIOError(f"{p}: cannot {verb}: too many levels of symbolic links")
        dest = os.path.join(os.path.dirname(p), os.readlink(p))
        try:
            return write_target(dest, make_dirs, verb, _links + 1)
        except PiezoUIOError as exc:
            if _links:
                raise
            raise PiezoUIOError(f"{p} (a symbolic link to) {exc}") from None
    head, name = os.path.split(p)
    parts = []  # the missing folders, innermost last
    while head and not os.path.isdir(head):  # os.path.isdir: the kernel's resolution of the whole string
        if os.path.islink(head):
            raise PiezoUIOError(f"{p}: cannot {verb}: {head!r} is a symbolic link to a directory that does "
                                "not exist")
        if os.path.lexists(head):
            raise PiezoUIOError(f"{p}: cannot {verb}: {head!r} is not a directory")
        head, part = os.path.split(head)
        parts.append(part)
    if parts and not make_dirs:
        missing = os.path.join(head, parts[-1])  # the first folder on the way that does not exist
        raise PiezoUIOError(f"{p}: cannot {verb}: the directory {missing!r} does not exist")
    if any(part in (".", "..") for part in parts):
        raise PiezoUIOError(f"{p}: cannot {verb}: goes through a directory that does not exist and back "
                            f"('..' after a missing directory)")
    return os.path.join(os.path.realpath(head or "."), *reversed(parts), name)


def output_kind(path: str | os.PathLike[str], verb: str = "write") -> str:
    """How :class:`AtomicWriter` writes ``path``:

    * ``"stdout"``: ``path`` is ``-``;
    * ``"through"``: an existing character or block device or a FIFO (``/dev/null``, a named pipe), after
      following symbolic links: opened and written in place, never replaced (no temporary file, no rename);
    * ``"atomic"``: a regular file or a new name: a temporary file in the directory of the real target
      (a symbolic link is followed: the link stays, its target gets the new content), renamed over it.

    Raises PiezoUIOError for a directory, a socket, or a path whose directory does not exist.
    """
    p = os.fspath(path)
    if p == STDOUT:
        return "stdout"
    try:
        st = os.stat(p)
    except FileNotFoundError:
        write_target(p, verb=verb)  # a missing folder on the way (or a dangling link into one): refused
        return "atomic"
    except OSError as exc:
        raise PiezoUIOError(f"{p}: cannot {verb}: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise PiezoUIOError(f"{p}: cannot {verb}: is a directory")
    if stat.S_ISREG(st.st_mode):
        return "atomic"
    if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) or stat.S_ISFIFO(st.st_mode):
        return "through"
    raise PiezoUIOError(f"{p}: cannot {verb}: not a regular file, device or FIFO")


class AtomicWriter:
    """Context manager writing a file atomically: a temporary file in the same directory, renamed over
    ``path`` with os.replace when the block ends normally (with the permissions of the file it replaces,
    or for a new file the usual ones, not mkstemp's 0600), deleted when it raises (any exception, including KeyboardInterrupt). ``mode`` "w" (text,
    UTF-8, newline "\\n") or "wb". Yields the open file object.

    Special outputs (see :func:`output_kind`) are never replaced: ``-`` writes to standard output, a
    device or FIFO is opened and written in place (``in_place`` is then True: no rename, nothing to
    remove on failure, and the file may not be seekable), and a symbolic link is followed (the link is
    kept; its target is replaced atomically).

    An OS error while creating, writing, closing or renaming becomes ``error(f"{path}: cannot {verb}:
    ...")`` (a full disk names the file); ``fsync=True`` flushes the data to the disk before the rename
    (small files that must survive a crash: model and observer files).
    """

    def __init__(self, path: str | os.PathLike[str], mode: str = "w", error: type[Exception] = PiezoUIOError,
                 verb: str = "write", fsync: bool = False):
        if mode not in ("w", "wb"):
            raise ValueError("mode must be 'w' or 'wb'")
        self.path = os.fspath(path)
        self.mode = mode
        self.error = error
        self.verb = verb
        self.fsync = fsync
        self.in_place = False
        self._tmp: str | None = None
        self._f: IO[Any] | None = None
        self._kind = ""

    def _fail(self, exc: OSError) -> Exception:
        return self.error(f"{self.path}: cannot {self.verb}: {exc.strerror or exc}")

    def __enter__(self) -> IO[Any]:
        try:
            self._kind = output_kind(self.path, self.verb)
        except PiezoUIOError as exc:
            raise self.error(str(exc)) from None
        if self._kind == "stdout":
            self.in_place = True
            sys.stdout.flush()
            out = sys.stdout if self.mode == "w" else getattr(sys.stdout, "buffer", None)
            if out is None:
                raise self.error(f"{self.path}: cannot {self.verb}: standard output takes no binary data here")
            self._f = out
            return out
        if self._kind == "through":
            self.in_place = True
            try:
                if self.mode == "w":
                    self._f = open(self.path, "w", encoding="utf-8", newline="\n")
                else:
                    self._f = open(self.path, "wb")
            except OSError as exc:
                raise self._fail(exc) from None
            return self._f
        # where the kernel resolves the path (a symbolic link: its target is replaced, the link stays)
        try:
            target = write_target(self.path, verb=self.verb)
        except PiezoUIOError as exc:
            raise self.error(str(exc)) from None
        self._target = target
        try:  # an existing file keeps its permissions; a new one gets the usual ones (not mkstemp's 0600)
            self._mode = stat.S_IMODE(os.stat(target).st_mode)
        except OSError:
            umask = os.umask(0)
            os.umask(umask)
            self._mode = 0o666 & ~umask
        directory = os.path.dirname(target)
        try:
            fd, self._tmp = tempfile.mkstemp(prefix="." + os.path.basename(target) + ".",
                                             suffix=".tmp", dir=directory)
        except OSError as exc:
            raise self._fail(exc) from None
        if self.mode == "w":
            self._f = os.fdopen(fd, "w", encoding="utf-8", newline="\n")
        else:
            self._f = os.fdopen(fd, "wb")
        return self._f

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        assert self._f is not None
        if self._kind == "stdout":
            try:
                self._f.flush()
            except OSError as e:
                if exc_type is None:
                    raise self._fail(e) from None
            if exc_type is not None and issubclass(exc_type, OSError) and not isinstance(exc, self.error):
                raise self._fail(exc) from None
            return
        if self._kind == "through":
            try:
                if exc_type is None and self.fsync:
                    self._f.flush()
                self._f.close()
            except OSError as e:
                if exc_type is None:
                    raise self._fail(e) from None
            if exc_type is not None and issubclass(exc_type, OSError):
                raise self._fail(exc) from None
            return
        assert self._tmp is not None
        try:
            if exc_type is None:
                if self.fsync:
                    self._f.flush()
                    os.fsync(self._f.fileno())
                self._f.close()
                os.chmod(self._tmp, self._mode)
                os.replace(self._tmp, self._target)
                self._tmp = None
        except OSError as e:
            raise self._fail(e) from None
        finally:
            if self._tmp is not None:
                try:
                    self._f.close()
                except OSError:
                    pass
                finally:
                    try:
                        os.unlink(self._tmp)
                    except OSError:
                        pass
                    self._tmp = None
        if exc_type is not None and issubclass(exc_type, OSError):
            # a write inside the block failed (a full disk): name the file
            raise self._fail(exc) from None
