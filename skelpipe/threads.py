"""Bounded producer / consumer threads for overlapping a stage's passes (decode, estimate, encode).

PyAV's decoder and encoder and the estimators' native code release the GIL, so one thread per
pass overlaps them on separate cores. Every queue is bounded, so memory stays flat in clip
length; an exception in a thread is re-raised in the caller, and the caller stopping early stops
the threads.
"""

from __future__ import annotations

import queue
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any

_END = object()


class _Failure:
    def __init__(self, exc: BaseException):
        self.exc = exc


def _put(q: queue.Queue, item: Any, stop: threading.Event) -> bool:
    """Put unless ``stop`` is set; returns False when stopped."""
    while not stop.is_set():
        try:
            q.put(item, timeout=0.1)
            return True
        except queue.Full:
            continue
    return False


def prefetch(items: Iterable, depth: int = 4, name: str = "prefetch") -> Iterator:
    """Iterate ``items`` in a background thread, at most ``depth`` items ahead of the consumer."""
    q: queue.Queue = queue.Queue(maxsize=max(1, depth))
    stop = threading.Event()

    def produce() -> None:
        try:
            for item in items:
                if not _put(q, item, stop):
                    return
        except BaseException as exc:  # re-raised in the consumer
            _put(q, _Failure(exc), stop)
            return
        finally:
            close = getattr(items, "close", None)       # a generator's files close in its own thread
            if close is not None:
                close()
        _put(q, _END, stop)

    thread = threading.Thread(target=produce, name=name, daemon=True)
    thread.start()
    try:
        while True:
            item = q.get()
            if item is _END:
                return
            if isinstance(item, _Failure):
                raise item.exc
            yield item
    finally:
        stop.set()
        thread.join()


class Sink:
    """Call ``fn(item)`` for every :meth:`put` item in a background thread, in order, with at most
    ``depth`` items waiting. :meth:`close` waits for the last one and re-raises its exception;
    used as a context manager, an exception in the body stops the thread without waiting."""

    def __init__(self, fn: Callable[[Any], None], depth: int = 4, name: str = "sink"):
        self._fn = fn
        self._q: queue.Queue = queue.Queue(maxsize=max(1, depth))
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._consume, name=name, daemon=True)
        self._thread.start()

    def _consume(self) -> None:
        while not self._stop.is_set():
            try:
                item = self._q.get(timeout=0.1)
            except queue.Empty:
                continue
            if item is _END:
                return
            try:
                self._fn(item)
            except BaseException as exc:  # re-raised by put / close
                self._error = exc
                self._stop.set()
                return

    def put(self, item: Any) -> None:
        if self._error is not None:
            raise self._error
        if not _put(self._q, item, self._stop) and self._error is not None:
            raise self._error

    def close(self) -> None:
        """Wait until every item is consumed; re-raise the consumer's exception."""
        _put(self._q, _END, self._stop)
        self._join()
        if self._error is not None:
            raise self._error

    def cancel(self) -> None:
        self._stop.set()
        self._join()

    def _join(self) -> None:
        """Wait for the thread, then drop ``fn``: an owner's bound method (``Sink(self._encode)``)
        would otherwise tie the owner and this Sink in a reference cycle, and the owner's native
        buffers (an encoder's, 1.3 MB per episode) would wait for a full garbage collection."""
        self._thread.join()
        self._fn = None

    def __enter__(self) -> Sink:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.cancel()


@contextmanager
def gil_switch_interval(seconds: float) -> Iterator[None]:
    """Run the block with Python's GIL switch interval at ``seconds`` (default 5 ms), then restore it.

    A thread coming back from GIL-free native code (an encoder between PyAV calls) waits until the
    thread holding the GIL in pure-Python code is asked to drop it, up to one interval. Where such
    a thread is a stage's critical path a shorter interval caps that wait."""
    before = sys.getswitchinterval()
    sys.setswitchinterval(seconds)
    try:
        yield
    finally:
        sys.setswitchinterval(before)


__all__ = ["gil_switch_interval", "prefetch", "Sink"]
