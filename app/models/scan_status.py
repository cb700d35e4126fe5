"""What the main window's status bar and the scan panel say about a scan, from its typed state and counts
(text for people only)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dualstage.instrument.dataset import Dataset
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.states import RunState
from dualstage.instrument.scan_plan import ScanPlan
from dualstage.instrument.scan_setup import frames_done
from dualstage.instrument.units import format_duration

#: The dialog a fault pause opens: its title and what the operator should do.
FAULT_TITLE = "The scan paused: a device or the disk failed"
FAULT_TODO = "Fix the cause, then press Resume (F6); or Abort (Shift+F5). Finished blocks are kept."


def running_status(state: RunState, path: Path | str) -> str | None:
    """The status line while a scan into ``path`` is active (None: keep the present line)."""
    return {
        RunState.PAUSED: f"paused: {path} (F6 resumes)",
        RunState.RUNNING: f"scanning into {path}",
        RunState.STOPPING: f"stopping: {path}",
    }.get(state)


def finished_status(state: RunState, path: Path | str | None) -> str:
    """The status line once the scan into ``path`` has ended in the final ``state``."""
    if state is RunState.DONE:
        return f"complete: {path} (next: File > Process the finished scan, Ctrl+P)"
    if state is RunState.FAILED:
        return f"failed: {path}"
    return f"aborted: {path} (File > Resume interrupted scan finishes it)"


def processed_status(path: Path | str) -> str:
    """The status line once the dataset at ``path`` has been processed."""
    return f"processed: {path} (next: Relight in the Process dialog, or File > Relight a dataset, Ctrl+R)"


def fault_detail(message: str) -> str:
    """The engine's pause message without its leading ``paused: `` (the dialog's title says so)."""
    return message.removeprefix("paused: ")


@dataclass(frozen=True)
class FrameCounts:
    """A scan's frames, in the words every panel uses: scan frames (one per scan point and exposure: what
    the engine counts as points, and the progress bar shows) and dark frames (laser off, per exposure)."""

    scan_done: int
    scan_total: int
    dark_done: int
    dark_total: int

    @classmethod
    def of(cls, plan: ScanPlan, dataset: Dataset) -> FrameCounts:
        """What ``dataset`` of ``plan`` holds (reads its journal: not on the GUI thread)."""
        darks = len(dataset.done_darks()) * plan.dark_frames
        total = plan.rows * plan.cols * len(plan.exposures)
        return cls(frames_done(plan, dataset), total, darks, plan.dark_frames * len(plan.exposures))

    def written_text(self) -> str:
        """``"96 of 192 scan frames and 6 of 6 dark frames"``."""
        text = f"{self.scan_done} of {self.scan_total} scan frames"
        return text + (f" and {self.dark_done} of {self.dark_total} dark frames" if self.dark_total else "")


def frames_text(done: int, total: int, dark_total: int) -> str:
    """The progress bar's words: ``"96 / 192 scan frames (+ 6 dark)"``."""
    return f"{done} / {total} scan frames" + (f" (+ {dark_total} dark)" if dark_total else "")


class ScanProgress:
    """What the scan panel's progress bar and rate line say, from the scan's events (see ``FrameCounts``).

    Before a scan the bar says so (no count). The rate and the ETA are shown only while the scan runs: a
    pause shows none, and once the run has ended (done, aborted, failed) they are gone, also when the
    display hands over the run's last frame after its final event.
    """

    def __init__(self) -> None:
        self.state: RunState | None = None
        self.done = self.total = self.dark_total = 0
        self.frames_per_second = 0.0
        self.eta_s: float | None = None

    def begin(self, counts: FrameCounts) -> None:
        """A scan starts, ``counts`` already written."""
        self.state = RunState.RUNNING
        self.done, self.total, self.dark_total = counts.scan_done, counts.scan_total, counts.dark_total
        self.frames_per_second, self.eta_s = 0.0, None

    def update(self, event: RunEvent) -> None:
        """Take the counts, the rate and the state of ``event``; a frame after the final event is late."""
        ended = self.state is not None and self.state.final
        if ended and event.frame is not None:
            return
        self.done, self.total = event.points_done, event.points_total
        if event.frame is None:
            self.state = event.state
        self.frames_per_second, self.eta_s = event.frames_per_second, event.eta_s

    @property
    def maximum(self) -> int:
        """The progress bar's maximum (at least 1: Qt shows a busy bar for 0)."""
        return max(1, self.total)

    def bar_text(self) -> str:
        if self.state is None:
            return "no scan yet"
        return frames_text(self.done, self.total, self.dark_total)

    def rate_text(self) -> str:
        if self.state is not RunState.RUNNING:
            return {None: "idle", RunState.PAUSED: "paused"}.get(self.state, "ended")
        rate = f"{self.frames_per_second:.0f} frames/s" if self.frames_per_second else "- frames/s"
        return f"{rate} \u00b7 {format_eta(self.eta_s)}"


def format_eta(seconds: float | None) -> str:
    """``"ETA 40 s"``, ``"ETA 12 min"``, ``"ETA 1.5 h"``; ``"ETA -"`` when unknown."""
    if seconds is None:
        return "ETA -"
    return f"ETA {format_duration(max(0.0, seconds))}"
