"""How the long outputs reach the disk (Linux): uncached O_DIRECT writing in I/O threads of its own
(:class:`DirectWriter`), or writing through the page cache with write-behind (:class:`WriteBehind`).

Both take bytes with ``write`` and end with ``finish`` (or ``abort``); elsewhere than Linux, or for short
outputs, they write as an ordinary file does. ``tools/bench_logs.py`` prints each way of writing's GB/s
and CPU s per GB.
"""

from __future__ import annotations

import ctypes
import errno
import mmap
import os
import queue
import sys
import threading
from typing import Any

import numpy as np

from piezo_uio.errors import LogError
from piezo_uio.logs.blocks import os_error

__all__ = ["sync_file_range", "WriteBehind", "supported", "DirectWriter"]


def sync_file_range() -> Any:
    """libc's sync_file_range (Linux), or None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        fn = ctypes.CDLL(None, use_errno=True).sync_file_range
    except (OSError, AttributeError):  # pragma: no cover - not glibc / musl
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_longlong, ctypes.c_longlong, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


class WriteBehind:
    """Write-behind for long outputs (Linux): once ``START`` bytes are written, each further ``STEP`` is
    handed to the disk as it is written, and what lies more than ``KEEP`` bytes behind the write
    position is waited for and dropped from the page cache. A 10 GB estimate then neither fills the page
    cache (evicting the user's files) nor needs fresh page-cache pages for all of it: the same pages are
    reused, which matters where fresh pages are slow to fault in (a virtual machine whose memory the host
    backs lazily; tools/bench_logs.py measures it). Does nothing elsewhere or for short outputs."""

    START = 16 << 20
    STEP = 8 << 20
    KEEP = 32 << 20
    _WRITE, _WAIT = 2, 1 | 2 | 4  # SYNC_FILE_RANGE_WRITE; WAIT_BEFORE | WRITE | WAIT_AFTER

    def __init__(self, f: Any, path: str):
        self.f = f
        self.path = path
        self.sfr = sync_file_range()
        try:
            self.fd = f.fileno() if self.sfr is not None and hasattr(os, "posix_fadvise") else -1
        except (OSError, ValueError, AttributeError):  # pragma: no cover - not a real file
            self.fd = -1
        self.started = 0  # bytes handed to writeback
        self.dropped = 0  # bytes waited for and dropped from the cache

    def _call(self, start: int, length: int, flags: int) -> None:
        if self.sfr(self.fd, start, length, flags) != 0:
            err = ctypes.get_errno()
            raise LogError(f"{self.path}: cannot write: {os.strerror(err)}")

    def write(self, data: Any) -> None:
        self.f.write(data)
        self.after_write()

    def finish(self) -> None:
        pass

    def abort(self) -> None:
        pass

    def after_write(self, pos: int | None = None) -> None:
        """After a write through ``f`` (pos None), or an ``os.pwrite`` on its descriptor ending at ``pos``
        (the output written in order)."""
        if self.fd < 0:
            return
        if pos is None:
            pos = self.f.tell()
        if pos < self.START or pos - self.started < self.STEP:
            return
        self.f.flush()
        self._call(self.started, pos - self.started, self._WRITE)
        self.started = pos
        drop_to = (pos - self.KEEP) // mmap.PAGESIZE * mmap.PAGESIZE
        if drop_to > self.dropped:
            self._call(self.dropped, drop_to - self.dropped, self._WAIT)
            os.posix_fadvise(self.fd, self.dropped, drop_to - self.dropped, os.POSIX_FADV_DONTNEED)
            self.dropped = drop_to


def supported() -> bool:
    """Uncached (O_DIRECT) writing can be tried here: Linux, with os.pwrite and fcntl."""
    return sys.platform.startswith("linux") and hasattr(os, "O_DIRECT") and hasattr(os, "pwrite")


class DirectWriter:
    """Uncached writing for long outputs (Linux O_DIRECT), with the writes to the disk in threads of their own.

    The output goes into one of ``BUFFERS`` page-aligned staging buffers of ``BUFFER`` bytes: copied in by
    ``write``, or formatted straight into it by ``write_formatted`` (CSV text, no copy). A buffer that is
    full (or too full for the next block) is handed to the I/O threads up to its last whole ``ALIGN``
    block, the rest carried to the start of the next buffer; they write it with ``pwrite`` on the file
    switched to direct I/O (on the first hand-over) while the next one is filled. The output then never
    goes through the page cache: a 10 GB estimate does not evict the user's files, costs no page-cache copy
    or writeback, and needs no fresh page-cache pages (slow to fault in on a VM whose memory the host backs
    lazily; ``tools/bench_logs.py`` prints each way of writing's GB/s and CPU s per GB). At ``finish`` the
    last buffer is written direct up to its last whole block, the rest through the page cache; an output
    shorter than one buffer is one ordinary write. Where the file system refuses direct I/O (at the fcntl,
    or a write failing with EINVAL) the same writes go through the page cache, with the write-behind of
    :class:`WriteBehind`.

    ``write`` raises the first failure of the I/O threads as a LogError naming the file; ``finish`` writes
    the rest and waits; ``abort`` drops what is pending. Not thread-safe: one writer thread calls it.
    """

    BUFFER = 4 << 20  # bytes per staging buffer: a multiple of ALIGN
    BUFFERS = 3  # one being filled, up to two being written
    IO_THREADS = 2  # two writes in flight: a virtual disk gives two more bandwidth than one
    ALIGN = 4096  # direct I/O alignment of addresses, sizes and offsets (a multiple of any block size)

    def __init__(self, f: Any, path: str):
        f.flush()
        self.f = f
        self.path = path
        self.fd = f.fileno()
        self.direct = False  # O_DIRECT is set on fd
        self._tried = False  # setting it was tried
        self.offset = 0  # file offset of the buffer being filled
        self.fill = 0  # bytes in it
        self.written = 0  # bytes the I/O thread has written
        self.direct_bytes = 0  # of which with direct I/O
        self._error: BaseException | None = None
        self._behind = WriteBehind(f, path)  # for writes through the page cache (direct I/O refused)
        self._cancel = False
        self._all: list[tuple[mmap.mmap, memoryview]] = []
        self._free: "queue.Queue" = queue.Queue()
        self._todo: "queue.Queue" = queue.Queue()
        self._cur: tuple[mmap.mmap, memoryview] | None = None
        self._threads = [threading.Thread(target=self._run, name=f"piezo_uio-io{i}", daemon=True)
                         for i in range(self.IO_THREADS)]
        self._count_lock = threading.Lock()
        self._behind_lock = threading.Lock()
        self._direct_lock = threading.Lock()
        self._started = False
        self._room = 0  # bytes of the last reserve()'s room not committed yet

    # -- the writer thread ------------------------------------------------------------------------------
    def write(self, data: Any) -> None:
        self._raise()
        with memoryview(data) as whole:
            mv = whole if whole.ndim == 1 and whole.format == "B" else whole.cast("B")
            try:
                n, pos = len(mv), 0
                while pos < n:
                    if self._cur is None:
                        self._cur = self._buffer()
                    k = min(n - pos, self.BUFFER - self.fill)
                    self._cur[1][self.fill:self.fill + k] = mv[pos:pos + k]
                    self.fill += k
                    pos += k
                    if self.fill == self.BUFFER:
                        self._submit()
            finally:
                if mv is not whole:
                    mv.release()

    def _buffer(self) -> tuple[mmap.mmap, memoryview]:
        try:
            return self._free.get_nowait()
        except queue.Empty:
            pass
        if len(self._all) < self.BUFFERS:
            mm = mmap.mmap(-1, self.BUFFER)  # anonymous: page-aligned
            buf = (mm, memoryview(mm))
            self._all.append(buf)
            return buf
        buf = self._free.get()  # all in flight: wait for one
        self._raise()
        return buf

    def write_formatted(self, fmt: Any, rows: np.ndarray, row_max: int, extra: int) -> None:
        """Format ``rows`` straight into the staging buffers (no copy): ``fmt(block, out)`` writes the text
        of ``block`` at the start of ``out``, a writeable buffer of at least ``len(block) * row_max + extra``
        bytes, and returns its parts [(0, length)]."""
        self._raise()
        i, n = 0, rows.shape[0]
        while i < n:
            m = self._fit(row_max, n - i, extra)
            if m < 1:
                raise ValueError(f"write_formatted: a row needs up to {row_max + extra} bytes, more than "
                                 f"a staging buffer ({self.BUFFER} B) holds")
            with self._cur[1][self.fill:] as out:
                parts = fmt(rows[i:i + m], out)
            if len(parts) != 1 or parts[0][0] != 0:
                raise RuntimeError("write_formatted: fmt must return [(0, length)]")
            self.fill += parts[0][1]
            i += m

    def reserve(self, unit: int, want: int) -> tuple[memoryview, int]:
        """Room in the buffer being filled for up to ``want`` items of ``unit`` bytes, to be written there in
        place (no copy) and then handed on with :meth:`commit`: (a writeable view of the room, how many
        items it holds, at least 1 and at most ``want``). Nothing is written until the commit; a reservation
        that is not committed is dropped by the next one. The view must be let go before :meth:`finish`."""
        self._raise()
        unit, want = int(unit), int(want)
        if not 0 < unit <= self.BUFFER - self.ALIGN or want < 1:
            raise ValueError(f"reserve: unit {unit} B (at most {self.BUFFER - self.ALIGN}) and want {want} (>= 1)")
        m = self._fit(unit, want)
        self._room = m * unit
        return self._cur[1][self.fill:self.fill + self._room], m

    def _fit(self, unit: int, want: int, extra: int = 0) -> int:
        """How many of ``want`` items of up to ``unit`` bytes (plus ``extra`` once) fit in the buffer being
        filled, at most ``want``; a buffer with little room left (fewer than 256 items) is handed on first."""
        if self._cur is None:
            self._cur = self._buffer()
        m = min(want, (self.BUFFER - self.fill - extra) // unit)
        if m < min(want, 256) and self.fill >= self.ALIGN:  # little room left: hand the buffer on
            self._submit()
            if self._cur is None:
                self._cur = self._buffer()
            m = min(want, (self.BUFFER - self.fill - extra) // unit)
        return m

    def commit(self, nbytes: int) -> None:
        """The first ``nbytes`` of the last :meth:`reserve`'s room are written: they are part of the output."""
        nbytes = int(nbytes)
        if self._cur is None or not 0 <= nbytes <= self._room:
            raise ValueError(f"commit: {nbytes} B, but the room reserved is {self._room} B")
        self._room = 0
        self.fill += nbytes
        if self.fill == self.BUFFER:
            self._submit()

    def _submit(self) -> None:
        """Hand the buffer being filled to the I/O thread, up to its last whole ALIGN block; the rest (a
        partly filled buffer) is carried to the start of the next one."""
        if not self._tried:
            self._tried = True
            self._set_direct(True)
        if not self._started:
            self._started = True
            for t in self._threads:
                t.start()
        whole = self.fill // self.ALIGN * self.ALIGN
        tail = self.fill - whole
        cur, nxt = self._cur, None
        if tail:
            nxt = self._buffer()
            nxt[1][:tail] = cur[1][whole:self.fill]
        self._todo.put((cur, self.offset, whole))
        self.offset += whole
        self._cur, self.fill = nxt, tail

    def _raise(self) -> None:
        exc = self._error
        if exc is None:
            return
        if isinstance(exc, LogError):
            raise exc
        if isinstance(exc, OSError):
            raise os_error(self.path, "write", exc)
        raise LogError(f"{self.path}: cannot write: {type(exc).__name__}: {exc}")

    def _stop_thread(self) -> None:
        if self._started:
            for _ in self._threads:
                self._todo.put(None)
            for t in self._threads:
                t.join()
            self._started = False

    def finish(self) -> None:
        """Write what is left, wait for the I/O thread, leave the file in ordinary (cached) mode."""
        self._stop_thread()
        self._raise()
        try:
            if self.fill:
                n = self.fill
                whole = n // self.ALIGN * self.ALIGN if self.direct else 0
                if whole:
                    self._pwrite(self._cur[1], self.offset, whole)
                self._set_direct(False)
                self._pwrite(self._cur[1], self.offset, n, whole)
                self.offset += n
                self.fill = 0
            self._set_direct(False)
        except (OSError, LogError) as exc:
            self._error = exc
        self._release()
        self._raise()

    def abort(self) -> None:
        """Drop what is pending (the output is being discarded)."""
        self._cancel = True
        self._stop_thread()
        try:
            self._set_direct(False)
        except OSError:
            pass
        self._release()

    def _release(self) -> None:
        for mm, mv in self._all:
            try:
                mv.release()
                mm.close()
            except BufferError:  # a view of a reserved room is still alive (an exception on the way): the
                pass  # mapping is unmapped when the last view of it goes
        self._all = []
        self._cur = None

    # -- the I/O thread ---------------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            item = self._todo.get()
            if item is None:
                return
            buf, offset, n = item
            try:
                if self._error is None and not self._cancel:
                    self._pwrite(buf[1], offset, n)
            except BaseException as exc:  # kept for the writer thread; the buffer goes back either way
                self._error = exc
            finally:
                self._free.put(buf)

    def _set_direct(self, on: bool) -> None:
        import fcntl  # (POSIX only: imported where direct I/O is used)

        with self._direct_lock:  # the two I/O threads may both turn it off
            if on == self.direct:
                return
            flags = fcntl.fcntl(self.fd, fcntl.F_GETFL)
            if not on:  # first, so that a write of the other I/O thread ending after the switch counts as cached
                self.direct = False
            try:
                fcntl.fcntl(self.fd, fcntl.F_SETFL, (flags | os.O_DIRECT) if on else (flags & ~os.O_DIRECT))
            except OSError:
                if not on:
                    self.direct = True  # (still set: as it is)
                    raise
                return  # not supported by this file system: stay cached
            self.direct = on

    def _fd_direct(self) -> bool:
        """O_DIRECT is set on the file (whatever self.direct says while the other thread switches it)."""
        import fcntl  # (POSIX only: imported where direct I/O is used)

        with self._direct_lock:
            return bool(fcntl.fcntl(self.fd, fcntl.F_GETFL) & os.O_DIRECT)

    def _pwrite(self, mv: memoryview, offset: int, n: int, start: int = 0) -> None:
        """Write mv[start:n] at offset + start, whole."""
        done = start
        while done < n:
            direct = self.direct
            try:
                with mv[done:n] as part:
                    k = os.pwrite(self.fd, part, offset + done)
            except OSError as exc:
                if exc.errno == errno.EINVAL and (direct or self._fd_direct()):  # refused for direct I/O:
                    self._set_direct(False)  # through the cache (the other I/O thread may be switching it)
                    continue
                raise
            if k <= 0:
                raise OSError(errno.EIO, "write returned no progress")
            done += k
            if direct and not self.direct:  # the other I/O thread turned direct I/O off meanwhile (EINVAL):
                direct = False  # this write may have gone either way; it is counted as cached
            with self._count_lock:
                self.written += k
                if direct:
                    self.direct_bytes += k
            if direct:
                if (offset + done) % self.ALIGN:  # a short write off the block grid: the rest cached
                    self._set_direct(False)
            elif self.direct_bytes == 0:  # direct I/O refused from the start: the page cache, written behind
                with self._behind_lock:  # one I/O thread at a time hands ranges to the disk
                    self._behind.after_write(offset + done)
