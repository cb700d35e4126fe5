"""The operator's main window scanning the virtual stage: to completion, paused, aborted and resumed.

Everything goes through the real window under Xvfb: the instrument panel connects, the editor holds the
plan, the buttons and shortcuts start, pause and abort. What the monitors showed is then compared with
the dataset the scan wrote.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys

import numpy as np
import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QMessageBox

from dualstage.app.models.scan_record import SATURATED_FRACTION
from dualstage.instrument.dataset import Dataset
from dualstage.instrument.dataset_lock import LOCK_NAME
from dualstage.instrument.engine.states import RunState

from .gui_helpers import StallMeter, connect, dialog, set_plan, wait_finished

pytestmark = pytest.mark.gui


def best_of_bracket(values, exposure, saturated):
    """The progress image's rule (scan_record): per pixel the longest unsaturated exposure, else the least
    saturated one. Arrays (E, R, C); returns (R, C)."""
    ok = saturated <= SATURATED_FRACTION
    rank = np.where(ok, exposure, -saturated - 1.0)  # any unsaturated beats every saturated one
    best = np.argmax(rank, axis=0)
    return np.take_along_axis(values, best[None], axis=0)[0]


def test_scan_to_completion_shows_what_the_dataset_holds(qtbot, window, tmp_path):
    connected = connect(qtbot, window, scene="glossy-sphere", seed=3)
    out = tmp_path / "scan"
    set_plan(window, out, rows=6, cols=8, exposures=[2e-6, 5e-4, 4e-3], block=[3, 4])
    picked = (150, 200)  # a fisheye pixel inside the circle: the progress image follows its direction
    window.fisheye.direction_picked.emit(*picked)
    window.fisheye.scale_combo.setCurrentText("linear")
    meter = StallMeter()
    meter.start()
    qtbot.mouseClick(window.scan_panel.start_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: window.session is not None and window.session.record.frames > 20, timeout=30_000)
    assert window.instrument_panel.indicators["camera"].state.value == "scanning"
    assert not window.instrument_panel.devices_box.isEnabled()  # the scan owns the devices
    wait_finished(qtbot, window)
    stall_ms = meter.stop()
    print(f"longest event-loop stall during the scan: {stall_ms:.1f} ms over {len(meter.gaps)} ticks")
    # Not a speed test (the stall scales with the machine: 26-29 ms on a normal day of the 2-core development
    # machine, 80 ms on a day it ran at half speed): the window stays responsive, and it never waits for the
    # scan, whose blocks take seconds here. docs/desktop-application.md quotes the measured figure.
    assert stall_ms < 250.0

    assert window.session.state is RunState.DONE
    assert window.scan_panel.start_button.isEnabled(), window.editor.problems()
    assert window.instrument_panel.devices_box.isEnabled()
    assert "complete" in window.scan_status.text()
    dataset = Dataset.open(out)
    assert dataset.is_complete()
    l_avg = np.asarray(dataset.telemetry("l_avg")[...], dtype=np.float64)
    exposure = np.asarray(dataset.telemetry("exposure")[...], dtype=np.float64)
    saturated = np.asarray(dataset.telemetry("saturated")[...], dtype=np.float64)
    stamps = np.asarray(dataset.telemetry("timestamp")[...])

    # The bounce-light series is every frame's L_avg in acquisition order, as the telemetry recorded it.
    series = window.session.record.series()
    order = np.argsort(stamps.reshape(-1), kind="stable")
    assert len(series.frame) == 3 * 6 * 8
    np.testing.assert_array_equal(series.l_avg, l_avg.reshape(-1, 3)[order])
    np.testing.assert_array_equal(series.saturated, saturated.reshape(-1)[order])  # both float32 values
    assert window.bounce.l_avg_label.text() != ""

    # The energy image is the best exposure's L_avg at every scan pixel, and the widget shows all of it.
    energy = window.session.record.progress_image("energy")
    np.testing.assert_allclose(energy, best_of_bracket(l_avg.mean(axis=-1), exposure, saturated), rtol=1e-12)
    assert np.isfinite(window.progress_image._values).all()

    # The picked-direction image: that fisheye pixel's value, (mean RGB - black) / t, from the raw frames.
    window.progress_image.mode_combo.setCurrentIndex(1)
    raw = np.asarray(dataset.frames[:, :, :, picked[0], picked[1], :], dtype=np.float64)  # (E, R, C, 3)
    black = window.calibration.camera.black_level_dn
    times = np.asarray(window.session.setup.plan.exposures)[:, None, None]  # exact (telemetry is float32)
    value = (raw.mean(axis=-1) - black) / times
    pixel_saturated = (raw.max(axis=-1) >= connected.saturation_dn).astype(float)
    direction = window.session.record.progress_image("direction")
    np.testing.assert_allclose(direction, best_of_bracket(value, exposure, pixel_saturated), rtol=1e-9)
    np.testing.assert_allclose(window.progress_image._values, direction, rtol=1e-12)

    # The fisheye monitor ends on the last frame taken, black subtracted.
    e, i, j = np.unravel_index(np.argmax(stamps), stamps.shape)
    last = np.asarray(dataset.frames[e, i, j], dtype=np.float64)
    shown = np.asarray(window.fisheye.image_item.image, dtype=np.float64)
    expected = np.clip(last - black, 0, None)
    np.testing.assert_allclose(shown.reshape(*expected.shape[:2], -1)[..., :3], expected, atol=1e-3)


def test_pause_and_resume_from_the_keyboard(qtbot, window, tmp_path):
    connect(qtbot, window)
    out = tmp_path / "scan"
    set_plan(window, out, rows=8, cols=8, exposures=[5e-4, 4e-3], block=[4, 4])
    qtbot.keyClick(window, Qt.Key.Key_F5)
    qtbot.waitUntil(lambda: window.session is not None and window.session.record.frames >= 10, timeout=30_000)
    qtbot.keyClick(window, Qt.Key.Key_F6)
    qtbot.waitUntil(lambda: window.scan_panel.pause_button.text() == "Resume", timeout=10_000)
    assert window.session.state is RunState.PAUSED
    held = window.session.record.frames
    qtbot.wait(400)
    assert window.session.record.frames == held  # nothing is taken while paused
    assert held < 2 * 64
    qtbot.mouseClick(window.scan_panel.pause_button, Qt.MouseButton.LeftButton)
    wait_finished(qtbot, window)
    assert window.session.state is RunState.DONE
    assert Dataset.open(out).is_complete()
    events = [json.loads(line)["event"] for line in (out / "journal.jsonl").read_text().splitlines()]
    assert "pause" in events and events[-1] == "done"


def test_abort_asks_first_keeps_finished_blocks_and_the_dataset_resumes(qtbot, window, tmp_path):
    connect(qtbot, window, scene="diffuse-sphere")
    out = tmp_path / "scan"
    set_plan(window, out, rows=8, cols=8, exposures=[5e-4, 4e-3], block=[2, 4])
    window.start_scan()
    session_blocks = lambda: len(window.session.setup.dataset.done_blocks()) if window.session else 0  # noqa: E731
    qtbot.waitUntil(lambda: session_blocks() >= 2, timeout=30_000)

    qtbot.keyClick(window, Qt.Key.Key_F5, Qt.KeyboardModifier.ShiftModifier)
    qtbot.waitUntil(lambda: dialog("confirm-dialog") is not None, timeout=5_000)
    box = dialog("confirm-dialog")
    assert "finished block stays on disk" in box.informativeText()
    qtbot.mouseClick(box.button(QMessageBox.StandardButton.Cancel), Qt.MouseButton.LeftButton)
    assert window.controller.active  # cancel changes nothing

    window.request_abort()
    qtbot.waitUntil(lambda: dialog("confirm-dialog") is not None, timeout=5_000)
    box = dialog("confirm-dialog")
    abort = next(b for b in box.buttons() if b.text() == "Abort scan")
    qtbot.mouseClick(abort, Qt.MouseButton.LeftButton)
    wait_finished(qtbot, window)
    assert window.session.state is RunState.IDLE
    assert "aborted" in window.scan_status.text()
    dataset = Dataset.open(out)
    written = dataset.done_blocks()
    assert 2 <= len(written) < len(dataset.all_blocks())
    before = {block: dataset.read_block(*block) for block in written}

    assert not (out / LOCK_NAME).exists()  # the aborted scan let go of the dataset
    # Another process writing it: the resume is refused with a dialog that names that process.
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        holder = {"pid": other.pid, "host": socket.gethostname(), "purpose": "process", "since": "now"}
        (out / LOCK_NAME).write_text(json.dumps(holder))
        window.resume_dataset(out)
        qtbot.waitUntil(lambda: dialog("error-dialog") is not None, timeout=20_000)
        assert f"in use by pid {other.pid}" in dialog("error-dialog").informativeText()
        dialog("error-dialog").accept()
    finally:
        other.kill()
        other.wait()
    (out / LOCK_NAME).unlink()

    # Resume it as the operator would (File > Resume interrupted scan, here without the folder dialog).
    aborted = window.session
    window.resume_dataset(out)
    qtbot.waitUntil(lambda: window.session is not aborted, timeout=20_000)  # the resumed scan has started
    seeded = window.session.record.progress_image("energy")
    assert np.isfinite(seeded).any()  # what was written is in the progress image before anything new
    wait_finished(qtbot, window)
    assert window.session.state is RunState.DONE
    dataset = Dataset.open(out)
    assert dataset.is_complete()
    for block, frames in before.items():  # finished frames were not taken again
        np.testing.assert_array_equal(dataset.read_block(*block), frames)
    assert np.isfinite(window.session.record.progress_image("energy")).all()


def test_a_lost_camera_pauses_with_a_dialog_and_resume_reconnects_and_finishes(qtbot, window, tmp_path):
    connected = connect(qtbot, window)
    out = tmp_path / "scan"
    set_plan(window, out, rows=4, cols=8, exposures=[4e-3], block=[2, 4])
    window.start_scan()
    qtbot.waitUntil(lambda: window.session is not None and window.session.record.frames >= 8, timeout=30_000)
    connected.instrument.camera.close()  # the camera's cable pulled mid-scan
    qtbot.waitUntil(lambda: dialog("error-dialog") is not None, timeout=20_000)
    box = dialog("error-dialog")
    assert "paused" in box.text().lower() and "Resume" in box.informativeText()
    assert window.session.state is RunState.PAUSED
    box.accept()
    qtbot.mouseClick(window.scan_panel.pause_button, Qt.MouseButton.LeftButton)  # reads "Resume"
    wait_finished(qtbot, window)
    assert window.session.state is RunState.DONE
    assert Dataset.open(out).is_complete()
