"""Processing a dataset from the window, without Qt: a background thread, its progress, cancel, continue.

``ProcessingJob(dataset)`` reads what the dataset is (``DatasetReadiness``: can it be processed, is a
stopped processing there to continue), runs ``process_dataset`` in a thread of its own on ``start``
(threads on this computer, or a ``dask.distributed`` scheduler address), and answers ``status()`` at any
time from the GUI thread (blocks done of total, seconds left, the summary or the error), which never
waits on it. ``cancel()`` stops it after the block that runs (the blocks done are kept); ``start`` again
continues with the others.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

from dualstage.instrument.dataset import Dataset
from dualstage.instrument.dataset_info import field_state
from dualstage.instrument.dataset_verify import RAW_ARRAYS, journal_problems, verify_dataset
from dualstage.instrument.process_dataset import ProcessingCancelled, process_dataset
from dualstage.instrument.units import format_duration

Process = Callable[..., dict[str, Any]]


class JobState(StrEnum):
    READY = "ready"
    RUNNING = "processing"
    CANCELLING = "stopping after the block that runs"
    DONE = "processed"
    CANCELLED = "cancelled"
    FAILED = "failed"

    @property
    def active(self) -> bool:
        return self in (JobState.RUNNING, JobState.CANCELLING)


@dataclass(frozen=True)
class DatasetReadiness:
    """What a dataset is to someone who wants to process it: ``problem`` ("" when it can be processed)
    and what there is already (``field``: "processed", "interrupted" or "none")."""

    path: Path
    problem: str
    field: str
    blocks: int
    exposures: int
    scan_pixels: int

    @classmethod
    def read(cls, path: Path) -> DatasetReadiness:
        """Open ``path`` (a folder); a path that is no dataset is a readiness with the reason."""
        try:
            dataset = Dataset.open(path)
        except (OSError, ValueError) as exc:
            return cls(path, str(exc), "none", 0, 0, 0)
        layout = dataset.layout
        nbr, nbc = layout.blocks
        problem = ""
        lost = journal_problems(dataset)
        # sizes and headers only (a few bytes a chunk): a changed byte is named when processing meets it
        damage = verify_dataset(path, only=RAW_ARRAYS, quick=True) if not lost else None
        if lost:
            problem = f"{lost[0]}: restore it from a copy, or run `dualstage verify --repair {path}`"
        elif damage is not None and not damage.ok:
            problem = damage.summary(listed=1).removeprefix(f"{path}: ")
        elif not dataset.is_complete():
            missing = len(dataset.missing_blocks())
            problem = (
                f"the scan is unfinished ({missing} of {layout.exposures * nbr * nbc} blocks missing): "
                "resume it first (File > Resume a dataset)"
            )
        return cls(path, problem, field_state(path), nbr * nbc, layout.exposures, layout.rows * layout.cols)

    def text(self) -> str:
        """One line: what the dataset holds and what processing it will do."""
        what = f"{self.scan_pixels} scan pixels, {self.exposures} exposure(s), {self.blocks} blocks"
        if self.problem:
            return self.problem if self.blocks == 0 else f"{what}: {self.problem}"
        return {
            "processed": f"{what}: processed already; processing again replaces its field",
            "interrupted": f"{what}: a processing was stopped part way; Continue processes the rest",
            "none": f"{what}: not processed yet",
        }.get(self.field, what)


@dataclass(frozen=True)
class JobStatus:
    """A snapshot: ``done`` of ``total`` blocks (``resumed`` of them from a stopped run), seconds since
    the start and about how many are left (None until a block was timed), the summary or the error."""

    state: JobState
    done: int = 0
    total: int = 0
    resumed: int = 0
    elapsed_s: float = 0.0
    seconds_left: float | None = None
    summary: dict[str, Any] | None = None
    error: str = ""

    def text(self) -> str:
        """One line for the dialog's status."""
        if self.state is JobState.READY:
            return "Ready: press Process."
        blocks = f"{self.done} of {self.total} blocks" if self.total else "starting"
        if self.state.active and self.total and self.done == self.total:
            return f"{self.state.value.capitalize()}: {blocks}; writing the preview cache\u2026"
        if self.state.active:
            left = (
                f", about {format_duration(self.seconds_left)} left" if self.seconds_left is not None else ""
            )
            earlier = f" ({self.resumed} done in an earlier run)" if self.resumed else ""
            return f"{self.state.value.capitalize()}: {blocks}{earlier}{left}"
        if self.state is JobState.DONE and self.summary is not None:
            s = self.summary
            return (
                f"Processed in {format_duration(self.elapsed_s)}: {s['scan_pixels']} scan pixels x "
                f"{s['texels']} texels ({s['raw_mb_per_s']} MB/s), {s['clipped_texels']} clipped texels. "
                "Press Relight."
            )
        if self.state is JobState.CANCELLED:
            return f"Cancelled after {blocks}: they are kept; press Continue to process the others."
        return f"Failed: {self.error}"


class ProcessingJob:
    """See the module docstring. ``process`` is ``process_dataset`` (a test may pass its own)."""

    def __init__(self, dataset: Path, *, process: Process = process_dataset) -> None:
        self.dataset = dataset
        self._process = process
        self._lock = threading.Lock()
        self._cancel = threading.Event()
        self._thread: threading.Thread | None = None
        self._status = JobStatus(JobState.READY)
        self._started = 0.0
        self._first: tuple[float, int] | None = None  # when the first progress came, and its count

    def status(self) -> JobStatus:
        """The newest snapshot, with the time since the start (any thread)."""
        with self._lock:
            status = self._status
            if status.state.active:
                return _with_time(status, time.monotonic() - self._started, self._first)
            return status

    def start(self, scheduler: str | None = None) -> None:
        """Process (or continue) in a new thread; ``scheduler``: None for threads, or an address."""
        with self._lock:
            if self._status.state.active:
                raise RuntimeError(f"{self.dataset}: it is being processed already")
            self._cancel.clear()
            self._started, self._first = time.monotonic(), None
            self._status = JobStatus(JobState.RUNNING)
        self._thread = threading.Thread(
            target=self._work, args=(scheduler,), name="dualstage-process", daemon=True
        )
        self._thread.start()

    def cancel(self) -> None:
        """Stop after the block that runs (no effect when nothing runs)."""
        with self._lock:
            if self._status.state is JobState.RUNNING:
                self._cancel.set()
                self._status = _replace(self._status, state=JobState.CANCELLING)

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the thread (tests, and closing the window); whether it has ended."""
        if self._thread is not None:
            self._thread.join(timeout)
            return not self._thread.is_alive()
        return True

    def _progress(self, done: int, total: int) -> None:
        with self._lock:
            first = self._status.total == 0
            resumed = done if first else self._status.resumed
            again = done < self._status.done  # a second pass (float16 overflowed): time it afresh
            if self._first is None or again:
                self._first = (time.monotonic(), done)
            self._status = _replace(self._status, done=done, total=total, resumed=0 if again else resumed)

    def _work(self, scheduler: str | None) -> None:
        try:
            summary = self._process(
                self.dataset, scheduler=scheduler, progress=self._progress, cancelled=self._cancel.is_set
            )
        except ProcessingCancelled as stop:
            self._end(JobState.CANCELLED, done=stop.done, total=stop.total)
        except Exception as exc:
            self._end(JobState.FAILED, error=str(exc) or type(exc).__name__)
        else:
            self._end(JobState.DONE, summary=summary)

    def _end(self, state: JobState, **fields: Any) -> None:
        with self._lock:
            elapsed = time.monotonic() - self._started
            self._status = _replace(self._status, state=state, elapsed_s=elapsed, seconds_left=None, **fields)


def _with_time(status: JobStatus, elapsed: float, first: tuple[float, int] | None) -> JobStatus:
    """``status`` with its elapsed time and the time left at the rate since the first progress."""
    left = None
    if first is not None and status.done > first[1]:
        rate = (status.done - first[1]) / max(time.monotonic() - first[0], 1e-9)
        left = (status.total - status.done) / rate
    return _replace(status, elapsed_s=elapsed, seconds_left=left)


def _replace(status: JobStatus, **fields: Any) -> JobStatus:
    return JobStatus(**{**status.__dict__, **fields})
