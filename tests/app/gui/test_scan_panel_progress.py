"""The scan panel's progress bar and rate line: no "0 / 1" before a scan, dark frames named, no ETA after
the run ended (a real panel)."""

import numpy as np
import pytest

from dualstage.app.models.scan_status import FrameCounts
from dualstage.app.qt.scan_panel import QtScanPanel
from dualstage.instrument.devices import Frame, FrameMetadata
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.states import Reason, RunState

pytestmark = pytest.mark.gui


def test_the_progress_bar_names_its_frames_and_the_eta_goes_with_the_run(qtbot):
    panel = QtScanPanel()
    qtbot.addWidget(panel)
    assert panel.progress.text() == "no scan yet"
    panel.begin_progress(FrameCounts(scan_done=0, scan_total=1024, dark_done=0, dark_total=8))
    panel.show_progress(RunEvent(RunState.RUNNING, Reason.PROGRESS, 100, 1024, 20.0, 46.2))
    assert panel.progress.text() == "100 / 1024 scan frames (+ 8 dark)"
    assert "ETA 46 s" in panel.progress_label.text()
    panel.show_progress(RunEvent(RunState.IDLE, Reason.ABORTED, 101, 1024, 20.0, 46.1))
    assert "ETA" not in panel.progress_label.text()
    meta = FrameMetadata(index=0, timestamp=0.0, exposure=1e-3, gain=1.0, saturated_fraction=0.0)
    frame = Frame(np.zeros((2, 2, 3), dtype=np.uint16), meta)
    late = RunEvent(RunState.RUNNING, Reason.PROGRESS, 101, 1024, 20.0, 46.1, frame=frame, pixel=(0, 0, 0))
    panel.show_progress(late)  # the display shows the run's last frame after its final event
    assert "ETA" not in panel.progress_label.text()
