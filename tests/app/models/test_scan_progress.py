"""The scan panel's progress, in one set of words: scan frames and dark frames, no count before a scan, no
rate or ETA once the run has ended (Qt-free)."""

from __future__ import annotations

import numpy as np

from dualstage.app.models.scan_status import FrameCounts, ScanProgress, format_eta
from dualstage.instrument.devices import Frame, FrameMetadata
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.states import Reason, RunState
from dualstage.instrument.scan_plan import ScanPlan

COUNTS = FrameCounts(scan_done=0, scan_total=1024, dark_done=0, dark_total=8)


def event(state, reason, done, *, frame=False):
    meta = FrameMetadata(index=0, timestamp=0.0, exposure=1e-3, gain=1.0, saturated_fraction=0.0)
    image = Frame(np.zeros((2, 2, 3), dtype=np.uint16), meta) if frame else None
    return RunEvent(state, reason, done, 1024, 30.0, (1024 - done) / 30.0, frame=image, pixel=(0, 0, 0))


def test_before_a_scan_the_bar_says_so_and_counts_nothing():
    progress = ScanProgress()
    assert progress.bar_text() == "no scan yet"
    assert progress.rate_text() == "idle"
    assert progress.maximum == 1


def test_scan_frames_and_dark_frames_are_named_apart_everywhere():
    progress = ScanProgress()
    progress.begin(COUNTS)
    progress.update(event(RunState.RUNNING, Reason.PROGRESS, 512, frame=True))
    assert progress.bar_text() == "512 / 1024 scan frames (+ 8 dark)"
    assert progress.rate_text() == "30 frames/s \u00b7 ETA 17 s"
    assert COUNTS.written_text() == "0 of 1024 scan frames and 0 of 8 dark frames"
    plan = ScanPlan.model_validate(
        {"rows": 16, "cols": 16, "exposures": [1e-4, 1e-3, 1e-2, 2e-2], "dark_frames": 2}
    )
    described = plan.estimate(
        frame_shape=(8, 8, 3), bytes_per_sample=2, frame_interval_s=0.0, move_s=0.0
    ).describe()
    assert described.startswith("256 points, 1024 scan frames (+ 8 dark),")


def test_the_eta_goes_when_the_run_ends_and_a_late_frame_does_not_bring_it_back():
    for final, reason in ((RunState.IDLE, Reason.ABORTED), (RunState.DONE, Reason.DONE)):
        progress = ScanProgress()
        progress.begin(COUNTS)
        progress.update(event(RunState.RUNNING, Reason.PROGRESS, 300, frame=True))
        progress.update(event(final, reason, 301))
        assert "ETA" not in progress.rate_text() and progress.rate_text() == "ended"
        progress.update(event(RunState.RUNNING, Reason.PROGRESS, 301, frame=True))  # shown after the end
        assert "ETA" not in progress.rate_text()
        assert progress.bar_text() == "301 / 1024 scan frames (+ 8 dark)"


def test_a_pause_shows_no_eta():
    progress = ScanProgress()
    progress.begin(COUNTS)
    progress.update(event(RunState.PAUSED, Reason.PAUSED_BY_USER, 40))
    assert progress.rate_text() == "paused"
    assert format_eta(None) == "ETA -" and format_eta(7200.0) == "ETA 2.0 h"
