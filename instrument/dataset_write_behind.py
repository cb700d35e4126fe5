"""Write-behind: a dataset's writes pipelined over two threads, so the scan hands a block over and goes on.

One thread stores each write (Zarr compresses the block and writes its chunk files to the page cache), the
other makes it durable (fsync) and then journals it, so block N + 1 compresses while block N is fsync'ed.
The writes are done, and journaled, in the order they were handed over; at most ``depth`` are held at once
(``submit`` waits for room), which bounds the memory to ``depth`` blocks besides the one being acquired.

Durability is ``Dataset.write_block``'s: a write is journaled only once its chunk files are fsync'ed, so
the journal lists only durable work. A crash loses at most the writes in flight: the journal does not list
them, and a resume takes them again.

A failure (a write, an fsync or the journal line, ``DatasetWriteError`` naming the file and the block) is
raised once, at the next ``submit``, ``check``, ``flush`` or ``close``. Every write handed over after the
failed one and still in flight is set aside, not journaled (its files may be on disk, unlisted, as after a
crash), so the journal never lists a block out of order. The failed write and those set aside are done
again, in their order, before anything else at the next ``submit``, ``check`` or ``flush`` after the error
was raised: a caller that retries after a failure (the engine, once the operator has resumed) loses
nothing. ``close`` instead drops them (they stay missing, for a resume).

A staged write holds the caller's arrays, not copies: they must not change until the write is journaled
(the raster plan fills a new block buffer per block; ``dualstage bench ingest`` cycles ``depth + 1``).
"""

from __future__ import annotations

import itertools
import statistics
import threading
import time
from collections import deque
from dataclasses import dataclass, field

from .dataset import Dataset, StagedWrite

#: Writes in flight: one fsync'ed while the next compresses; the engine and the benchmark use it.
WRITE_DEPTH = 2


@dataclass(eq=False)
class _Job:
    number: int  # order handed over, kept through a retry
    staged: StagedWrite
    seconds: list[float] = field(default_factory=list)  # store, make durable, journal


class WriteBehind:
    """Pipelined writes into ``dataset`` (open for writing); see the module docstring.

    Use from one thread (the engine's); ``close`` when done, which stops its two threads. ``timings`` keeps,
    per write journaled, the seconds of its three steps (store, make durable, journal), for the benchmark.
    """

    def __init__(self, dataset: Dataset, *, depth: int = WRITE_DEPTH) -> None:
        if depth < 1:
            raise ValueError(f"depth: at least one write in flight, got {depth}")
        self.dataset = dataset
        self.depth = depth
        self.timings: list[tuple[float, float, float]] = []
        self._cond = threading.Condition()
        self._to_store: deque[_Job] = deque()
        self._to_sync: deque[_Job] = deque()
        self._in_flight = 0  # handed over, neither journaled nor set aside
        self._numbers = itertools.count()
        self._failure: BaseException | None = None  # not yet raised
        self._failed = False  # since a failure, until its redo: what is in flight is set aside
        self._redo: list[_Job] = []
        self._closed = False
        self._threads = [
            threading.Thread(target=self._run, args=(step,), name=f"dualstage-{step}", daemon=True)
            for step in ("store", "sync")
        ]
        for thread in self._threads:
            thread.start()

    # --- the caller's side ------------------------------------------------------------------------
    @property
    def in_flight(self) -> int:
        """Writes handed over and not yet journaled (nor set aside by a failure)."""
        with self._cond:
            return self._in_flight

    def submit(self, staged: StagedWrite) -> None:
        """Hand ``staged`` over; returns once it is queued, after waiting while ``depth`` writes are in
        flight. Raises a failure of an earlier write (``staged`` is then not taken: submit it again)."""
        with self._cond:
            self._settle()
            while self._in_flight >= self.depth and self._failure is None:
                self._cond.wait()
            self._raise_failure()
            self._queue(_Job(next(self._numbers), staged))

    def check(self) -> None:
        """Raise a failure of an earlier write now, if there was one; redo what a failure set aside."""
        with self._cond:
            self._settle()

    def flush(self) -> None:
        """Wait until every write handed over is durable and journaled; raise a failure (what it set
        aside is done again by the next ``submit``, ``check`` or ``flush``)."""
        with self._cond:
            self._settle()
            while self._in_flight and self._failure is None:
                self._cond.wait()
            self._raise_failure()

    def drain(self) -> None:
        """Wait until nothing is in flight (journaled or set aside by a failure); raises nothing: a failure
        is raised by the next ``submit``, ``check``, ``flush`` or ``close``."""
        with self._cond:
            while self._in_flight:
                self._cond.wait()

    def close(self) -> None:
        """Wait for what is in flight, stop the threads, and raise a failure not yet raised. Writes set
        aside by a failure already raised are dropped: not journaled, missing for a resume."""
        with self._cond:
            while self._in_flight:
                self._cond.wait()
            self._closed = True
            self._redo.clear()
            self._cond.notify_all()
        for thread in self._threads:
            thread.join()
        with self._cond:
            self._raise_failure()

    def median_seconds(self) -> tuple[float, float, float]:
        """The median seconds of each step (store, make durable, journal) over the writes journaled."""
        if not self.timings:
            return (0.0, 0.0, 0.0)
        store, durable, journal = zip(*self.timings, strict=True)
        return (statistics.median(store), statistics.median(durable), statistics.median(journal))

    def _settle(self) -> None:
        """(holding the lock) Raise a failure not yet raised; after one raised, wait until everything in
        flight is set aside, then queue the failed write and those set aside again, in order."""
        if self._closed:
            raise RuntimeError(f"{self.dataset.path}: the write-behind writer is closed")
        self._raise_failure()
        if not self._failed:
            return
        while self._in_flight:
            self._cond.wait()
        self._failed = False
        redo, self._redo = sorted(self._redo, key=lambda job: job.number), []
        for job in redo:
            job.seconds.clear()
            self._queue(job)

    def _raise_failure(self) -> None:
        failure, self._failure = self._failure, None
        if failure is not None:
            raise failure

    def _queue(self, job: _Job) -> None:
        self._in_flight += 1
        self._to_store.append(job)
        self._cond.notify_all()

    # --- the two threads --------------------------------------------------------------------------
    def _run(self, step: str) -> None:
        """One step's thread: ``store`` takes the queued writes and stores them, ``sync`` makes each stored
        one durable and journals it; both in order, until ``close``."""
        queue = self._to_store if step == "store" else self._to_sync
        dataset = self.dataset
        while True:
            with self._cond:
                while not queue and not self._closed:
                    self._cond.wait()
                if not queue:
                    return
                job = queue.popleft()
                if self._failed:  # after a failure nothing is journaled before the failed write's redo
                    self._set_aside(job, None)
                    continue
            try:
                started = time.perf_counter()
                if step == "store":
                    dataset.store(job.staged)
                else:
                    dataset.make_durable(job.staged)
                    job.seconds.append(time.perf_counter() - started)
                    started = time.perf_counter()
                    dataset.journal_written(job.staged)
                job.seconds.append(time.perf_counter() - started)
            except BaseException as exc:  # raised in the caller's thread, at its next call
                with self._cond:
                    self._set_aside(job, exc)
                continue
            with self._cond:
                if step == "store":
                    self._to_sync.append(job)
                else:
                    self._in_flight -= 1
                    self.timings.append((job.seconds[0], job.seconds[1], job.seconds[2]))
                self._cond.notify_all()

    def _set_aside(self, job: _Job, failure: BaseException | None) -> None:
        """(holding the lock) Keep ``job`` for its redo; ``failure``: the error that started the set-aside."""
        if failure is not None and not self._failed:
            self._failure, self._failed = failure, True
        self._redo.append(job)
        self._in_flight -= 1
        self._cond.notify_all()
