"""An operator's whole session in the window, on the default virtual stage, as docs/operator-guide.md
walks it: connect, calibrate (the wizard takes the glossy ball out and puts it back), scan a small grid,
process, relight, turn the environment, export a still and a turntable, without a terminal.

With ``DUALSTAGE_GUIDE_SHOTS=DIR`` set, the walk also saves the guide's screenshots there
(``python -m pytest tests/app/gui/test_operator_session.py`` under Xvfb, then copy them to docs/images).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import QPoint, Qt
from PySide6.QtWidgets import QWidget, QWizard

from dualstage.app.models.calibration_wizard_model import SphereState, StepStatus
from dualstage.app.models.processing_job import JobState
from dualstage.instrument.calibration_steps import Verdict
from dualstage.instrument.dataset_info import field_state
from dualstage.instrument.engine.states import RunState

from .gui_helpers import connect, set_plan, wait_finished

pytestmark = pytest.mark.gui
SHOTS = os.environ.get("DUALSTAGE_GUIDE_SHOTS")
SHOT_WIDTH = 1000  # px: readable in the guide, small in the repository


def shoot(widget: QWidget, name: str) -> None:
    """Save ``widget`` as DIR/NAME.jpg when the guide's screenshots are wanted."""
    if not SHOTS:
        return
    Path(SHOTS).mkdir(parents=True, exist_ok=True)
    image = widget.grab().toImage()
    if image.width() > SHOT_WIDTH:
        image = image.scaledToWidth(SHOT_WIDTH, Qt.TransformationMode.SmoothTransformation)
    assert image.save(str(Path(SHOTS) / f"{name}.jpg"), "JPG", 82)


def _next(qtbot, wizard):
    button = wizard.button(QWizard.WizardButton.NextButton)
    assert button.isEnabled()
    qtbot.mouseClick(button, Qt.MouseButton.LeftButton)


def test_connect_calibrate_scan_process_relight_and_export_in_one_window(qtbot, window, tmp_path):
    window.resize(1500, 920)
    connected = connect(qtbot, window)  # the default instrument: the virtual stage with its glossy ball
    contents = connected.instrument.contents
    scans = tmp_path / "scans"
    set_plan(window, scans / "glossy", rows=8, cols=8, block=[4, 4])
    qtbot.waitUntil(lambda: not window.device_tasks.busy)
    shoot(window, "session-1-connected")

    # --- calibrate: the wizard takes the object out, runs every step, puts the object back -------------
    window.actions_by_key["calibrate"].trigger()
    wizard = window.calibration_wizard
    qtbot.waitUntil(lambda: wizard.model is not None, timeout=10_000)
    _next(qtbot, wizard)
    assert wizard.currentPage() is wizard.empty_page and contents.holds_object
    shoot(wizard, "session-2-empty-the-sphere")
    qtbot.mouseClick(wizard.empty_page.box.button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: wizard.model.sphere is SphereState.EMPTY, timeout=10_000)
    for step in wizard.model.steps:
        _next(qtbot, wizard)
        page = wizard.pages[step.name]
        qtbot.mouseClick(page.run_button, Qt.MouseButton.LeftButton)
        qtbot.waitUntil(lambda: wizard.model.running is None, timeout=60_000)
        state = wizard.model.state(step.name)
        assert state.status is StepStatus.DONE and state.verdict.verdict is Verdict.PASS, state.error
        if step.name == "laser_frame":
            shoot(wizard, "session-3-laser-frame")
    _next(qtbot, wizard)
    qtbot.mouseClick(wizard.summary.put_back.button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: wizard.model.sphere is SphereState.OBJECT_BACK, timeout=10_000)
    assert contents.holds_object
    rig = tmp_path / "rig.json"
    wizard.summary.file_edit.setText(str(rig))
    shoot(wizard, "session-4-save-calibration")
    qtbot.mouseClick(wizard.button(QWizard.WizardButton.FinishButton), Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: window.calibration_file == rig, timeout=10_000)
    qtbot.waitUntil(window.actions_by_key["start"].isEnabled, timeout=10_000)

    # --- scan ----------------------------------------------------------------------------------------
    assert not window.actions_by_key["process_scan"].isEnabled()
    window.actions_by_key["start"].trigger()
    wait_finished(qtbot, window)
    assert window.finished_event.state is RunState.DONE
    shoot(window, "session-5-scanned")
    dataset = scans / "glossy"
    assert "Process the finished scan" in window.scan_status.text()

    # --- process -------------------------------------------------------------------------------------
    assert window.actions_by_key["process_scan"].isEnabled()
    window.actions_by_key["process_scan"].trigger()
    process = window.process_dialogs[dataset.resolve()]
    qtbot.mouseClick(process.process_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: process.job.status().state is JobState.DONE, timeout=120_000)
    qtbot.waitUntil(process.relight_button.isEnabled, timeout=5_000)
    assert field_state(dataset) == "processed"
    assert window.scan_status.text().startswith(f"processed: {dataset}")
    shoot(process, "session-6-processed")

    # --- relight, turn, export -----------------------------------------------------------------------
    qtbot.mouseClick(process.relight_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: len(window.relight_windows) == 1, timeout=10_000)
    relight = window.relight_windows[0]
    qtbot.waitUntil(lambda: relight.gl is not None and relight.gl.frames > 0, timeout=30_000)
    gl = relight.gl
    before = relight.view.rotation.copy()
    centre = QPoint(gl.width() // 2, gl.height() // 2)
    qtbot.mousePress(gl, Qt.MouseButton.LeftButton, pos=centre)
    for step in range(1, 6):
        qtbot.mouseMove(gl, QPoint(centre.x() + 20 * step, centre.y()))
    qtbot.mouseRelease(gl, Qt.MouseButton.LeftButton, pos=QPoint(centre.x() + 100, centre.y()))
    turn = relight.view.rotation @ before.T
    assert math.degrees(math.acos(np.clip((np.trace(turn) - 1) / 2, -1, 1))) > 5  # the map turned
    relight.view.refine_after_s = 0.2
    qtbot.waitUntil(lambda: relight.view.showing_exact, timeout=30_000)
    shoot(relight, "session-7-relight")
    still = tmp_path / "relit.png"
    relight.save_still(still)
    qtbot.waitUntil(lambda: "written" in relight.export_label.text(), timeout=60_000)
    assert still.stat().st_size > 0
    turntable = tmp_path / "turntable_%02d.png"
    relight.save_turntable(turntable, 4)
    qtbot.waitUntil(
        lambda: "turntable" in relight.export_label.text() and "written" in relight.export_label.text(),
        timeout=60_000,
    )
    assert sorted(p.name for p in tmp_path.glob("turntable_*.png")) == [
        f"turntable_{k:02d}.png" for k in range(4)
    ]
    relight.close()
