"""Work that may wait (devices, disk) runs off the GUI thread; its result comes back as a queued call.

``QtTaskQueue.submit(work, done, failed)`` runs ``work()`` in the queue's one worker thread (so the device
calls of one queue never overlap) and then calls ``done(result)`` or ``failed(exception)`` in the GUI
thread, through a Qt signal (queued across threads). The GUI thread never waits on the worker.

The queue is usually a child of a window; when the window is deleted while work runs (the relight window
closed during an exact relight), the work finishes in the worker and its result is dropped, silently: the
signal the worker emits belongs to a relay that the queue does not parent, so it outlives the queue.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import shiboken6
from PySide6.QtCore import QObject, Signal, Slot

log = logging.getLogger(__name__)


class _Relay(QObject):
    """Carries a finished task from the worker to the GUI thread; it has no parent, so it is not deleted
    with the queue's window (an emit on a deleted object raises in the worker)."""

    finished = Signal(object, object, object)  # callback, result or exception, is_error


class QtTaskQueue(QObject):
    """One worker thread named ``name``; see the module docstring."""

    def __init__(self, name: str, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=name)
        self._relay = _Relay()  # lives in this (the GUI) thread, owned by this Python object
        self._relay.finished.connect(self._deliver)  # gone with the queue: Qt drops the connection
        self.pending = 0
        self.closed = False

    def submit(
        self,
        work: Callable[[], Any],
        done: Callable[[Any], None] | None = None,
        failed: Callable[[BaseException], None] | None = None,
    ) -> Future[Any] | None:
        """Run ``work`` in the worker; ``done``/``failed`` are then called in the GUI thread.

        After ``shutdown`` (the window is closing) nothing runs and None is returned: events still
        queued then (a scan's last state change) must not start device work any more.
        """
        if self.closed:
            log.debug("not run, the queue is shut down: %s", work)
            return None
        self.pending += 1
        future = self._pool.submit(work)
        relay = self._relay

        def finished(f: Future[Any]) -> None:
            exc = f.exception()
            if exc is not None:
                relay.finished.emit(failed, exc, True)
            else:
                relay.finished.emit(done, f.result(), False)

        future.add_done_callback(finished)
        return future

    @Slot(object, object, object)
    def _deliver(self, callback: Callable[[Any], None] | None, value: Any, is_error: bool) -> None:
        if not shiboken6.isValid(self):  # the window went while the signal was queued
            return
        self.pending -= 1
        if callback is not None:
            callback(value)
        elif is_error:
            log.error("background task failed: %s", value)

    @property
    def busy(self) -> bool:
        return self.pending > 0

    def shutdown(self, *, wait: bool = True) -> None:
        """Stop taking work; with ``wait``, finish what was submitted (only at exit, never mid-session)."""
        self.closed = True
        self._pool.shutdown(wait=wait, cancel_futures=not wait)
