"""The two threads around the observer in :func:`piezo_uio.pipeline.estimate.estimate_log`: the reader
runs ahead (:class:`ReadAhead`), the writer behind (:class:`OrderedWriter`); items, results and errors
keep the sequential order."""

from __future__ import annotations

import queue
import threading
from concurrent.futures import ThreadPoolExecutor

from piezo_uio.pipeline.signals import future_result, queue_get

__all__ = ["ReadAhead", "OrderedWriter"]


class ReadAhead:
    """Iterates ``it`` in a background thread, at most ``depth`` items ahead; items and the exception
    that ends ``it`` come out in order. Closing (the with block's end) stops the thread and closes ``it``."""

    _END = object()

    def __init__(self, it, depth: int = 2):
        self._it = it
        self._q: "queue.Queue" = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="piezo_uio-reader", daemon=True)
        self._thread.start()

    def _put(self, item) -> bool:
        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _run(self) -> None:
        try:
            for item in self._it:
                if not self._put((True, item)):
                    return
            self._put((True, self._END))
        except BaseException as exc:  # handed to the consumer, raised there
            self._put((False, exc))
        finally:
            close = getattr(self._it, "close", None)
            if close is not None:
                close()

    def __iter__(self):
        while True:
            ok, item = queue_get(self._q)
            if not ok:
                raise item
            if item is self._END:
                return
            yield item

    def __enter__(self) -> "ReadAhead":
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self._stop.set()
        if exc_type is not None and issubclass(exc_type, KeyboardInterrupt):
            # interrupted (Ctrl-C, SIGTERM, SIGHUP): the reader may be blocked in a read that never returns
            # (a pipe, a stalled network file); give it a moment, then leave it (a daemon thread) so that
            # the outputs are cleaned up and the process can end
            self._thread.join(timeout=1.0)
            return
        self._thread.join()


class OrderedWriter:
    """Runs the submitted writes in order in one background thread, at most ``depth`` pending; the first
    failure is raised by the next submit or at the end of the with block (before the file is closed)."""

    def __init__(self, depth: int = 2):
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="piezo_uio-writer")
        self._pending: list = []
        self._depth = depth

    def submit(self, fn, *args) -> None:
        while len(self._pending) >= self._depth:
            future_result(self._pending.pop(0))
        self._pending.append(self._pool.submit(fn, *args))

    def __enter__(self) -> "OrderedWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                while self._pending:
                    future_result(self._pending.pop(0))
        finally:
            for f in self._pending:
                f.cancel()
            self._pool.shutdown(wait=True)
