"""The main window around the scan: plugins (a broken one too), device control, the plan's validation,
settings that persist, closing during a scan, and how the command line opens the window."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from PySide6.QtCore import QPoint, QPointF, Qt
from PySide6.QtGui import QWheelEvent
from PySide6.QtWidgets import QApplication

from dualstage.app.cli import main as cli
from dualstage.app.qt import application
from dualstage.instrument.dataset import Dataset
from dualstage.instrument.engine.states import RunState
from dualstage.instrument.registry import PluginRegistry

from .gui_helpers import SMALL_PLAN, connect, dialog, set_plan, wait_finished

pytestmark = pytest.mark.gui


def test_a_broken_plugin_is_listed_with_its_error_and_the_rest_works(
    qtbot, make_window, install_distribution
):
    install_distribution(
        "broken-camera",
        {"broken_camera": "raise ImportError('libfancycam.so: cannot open shared object')\n"},
        {"fancy-camera": "broken_camera:PLUGIN"},
    )
    window = make_window(registry=PluginRegistry())
    label = window.instrument_panel.chooser.broken_label
    assert label.isVisible()
    assert "fancy-camera" in label.text() and "libfancycam.so" in label.text()
    combos = window.instrument_panel.chooser.device_combos.values()
    assert all(combo.findText("fancy-camera") < 0 for combo in combos)  # not offered as a device
    connected = connect(qtbot, window)
    assert connected.choice.instrument == "virtual-stage"


def test_a_bad_plugin_option_fails_to_connect_with_a_dialog_naming_it(qtbot, window):
    # a key only the plugin itself can check (the chooser checks declared defaults and choices first)
    window.instrument_panel.chooser.set_option("virtual-stage", "overrides", {"teapot": 1})
    qtbot.mouseClick(window.instrument_panel.connect_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dialog("error-dialog") is not None, timeout=20_000)
    box = dialog("error-dialog")
    assert "Connecting the instrument failed" in box.text()
    assert "teapot" in box.informativeText()
    assert window.instrument_panel.indicators["galvo"].state.value == "failed"
    assert window.instrument_panel.connected is None
    box.accept()


def test_a_status_read_before_a_move_does_not_overwrite_the_move_target(qtbot, window):
    # Connecting asks for the device status; an operator who presses Go before it arrives keeps the target
    # (the status, read before the move, used to reset the boxes, and the next jog started from there).
    connect(qtbot, window)
    panel = window.instrument_panel
    panel.refresh_status()  # queued before the move, in the one device thread: answered first
    panel.galvo_x.setValue(2000)
    panel.galvo_y.setValue(-3000)
    qtbot.mouseClick(panel.go_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: "(2000, -3000)" in panel.readback_label.text(), timeout=10_000)
    qtbot.waitUntil(lambda: window.device_tasks.pending == 0, timeout=10_000)
    assert (panel.galvo_x.value(), panel.galvo_y.value()) == (2000, -3000)
    assert "(2000, -3000)" in panel.readback_label.text()


def test_the_device_panel_moves_the_galvo_switches_the_laser_and_shows_live_frames(qtbot, window):
    connected = connect(qtbot, window)
    panel = window.instrument_panel
    panel.galvo_x.setValue(2000)
    panel.galvo_y.setValue(-3000)
    qtbot.mouseClick(panel.go_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: "(2000, -3000)" in panel.readback_label.text(), timeout=10_000)
    qtbot.mouseClick(panel.jog_buttons["\u2192"], Qt.MouseButton.LeftButton)  # one step of 1000 to the right
    qtbot.waitUntil(lambda: "(3000, -3000)" in panel.readback_label.text(), timeout=10_000)
    assert connected.instrument.galvo.position() == (3000, -3000)

    panel.laser_mw.setValue(2.5)
    panel.laser_on.setChecked(True)
    qtbot.waitUntil(lambda: panel.interlock_label.text() == "interlock: closed", timeout=10_000)
    assert connected.instrument.laser.enabled and connected.instrument.laser.power == pytest.approx(2.5e-3)

    panel.exposure.setValue(2e-3)
    panel.exposure.editingFinished.emit()
    qtbot.waitUntil(lambda: connected.instrument.camera.exposure == pytest.approx(2e-3), timeout=10_000)
    panel.live_box.setChecked(True)
    qtbot.waitUntil(lambda: window.fisheye.image_item.image is not None, timeout=10_000)
    first = np.array(window.fisheye.image_item.image)
    assert first.max() > 0  # the laser spot on the sphere's wall
    qtbot.waitUntil(lambda: panel.live_frames.taken_count >= 3, timeout=10_000)
    panel.live_box.setChecked(False)
    panel.laser_on.setChecked(False)
    qtbot.waitUntil(lambda: not connected.instrument.laser.enabled, timeout=10_000)


def test_an_invalid_plan_is_flagged_and_cannot_start(qtbot, window, tmp_path):
    connect(qtbot, window)
    out = tmp_path / "scan"
    set_plan(window, out)
    assert window.scan_panel.start_button.isEnabled()
    exposures = window.editor.inputs["exposures"]
    exposures.selectAll()
    qtbot.keyClicks(exposures, "4m, abc")
    assert window.editor.plan() is None
    assert exposures.property("invalid") or "abc" in exposures.toolTip()
    assert not window.scan_panel.start_button.isEnabled()
    assert "exposures" in window.scan_panel.start_button.toolTip()
    qtbot.keyClick(window, Qt.Key.Key_F5)  # the shortcut refuses too, and says why
    qtbot.waitUntil(lambda: dialog("error-dialog") is not None, timeout=5_000)
    assert "plan has problems" in dialog("error-dialog").text()
    dialog("error-dialog").accept()
    assert not out.exists()
    exposures.selectAll()
    qtbot.keyClicks(exposures, "4m, 32m")
    assert window.scan_panel.start_button.isEnabled()


def test_layout_and_choices_persist_across_runs(qtbot, make_window, tmp_path):
    first = make_window("persist.ini")
    first.instrument_panel.chooser.set_option("virtual-stage", "scene", "mirror-sphere")
    set_plan(first, tmp_path / "scans" / "one", rows=5, cols=7)
    first.docks["log"].hide()
    first.fisheye.scale_combo.setCurrentText("log")
    first.fisheye.grid_box.setChecked(False)
    # Not the first start's size, and within the screen: restoring clamps a larger window to it.
    screen = first.screen().availableGeometry()
    size = (min(1480, screen.width()), min(880, screen.height()))
    first.resize(*size)
    first.close()

    second = make_window("persist.ini")
    choice = second.instrument_panel.choice()
    assert choice.instrument == "virtual-stage"
    assert choice.options["virtual-stage"]["scene"] == "mirror-sphere"
    plan = second.editor.plan()
    assert (plan.rows, plan.cols) == (5, 7)
    assert second.scan_panel.output_path().parent == tmp_path / "scans"  # a new name in the same folder
    assert not second.docks["log"].isVisible()
    assert second.fisheye.scale_combo.currentText() == "log" and not second.fisheye.grid_box.isChecked()
    assert (second.width(), second.height()) == size


def test_closing_during_a_scan_asks_then_stops_keeping_what_was_written(qtbot, window, tmp_path):
    connect(qtbot, window)
    out = tmp_path / "scan"
    set_plan(window, out, rows=8, cols=8, exposures=[5e-4, 4e-3], block=[2, 4])
    window.start_scan()
    qtbot.waitUntil(
        lambda: window.session is not None and bool(window.session.setup.dataset.done_blocks()),
        timeout=30_000,
    )
    window.close()
    qtbot.waitUntil(lambda: dialog("confirm-dialog") is not None, timeout=5_000)
    assert window.isVisible()  # nothing happens before the operator answers
    box = dialog("confirm-dialog")
    stop = next(b for b in box.buttons() if b.text() == "Stop and quit")
    qtbot.mouseClick(stop, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: not window.isVisible(), timeout=30_000)
    dataset = Dataset.open(out)
    assert dataset.done_blocks() and not dataset.is_complete()
    events = [json.loads(line)["event"] for line in (out / "journal.jsonl").read_text().splitlines()]
    assert events[-1] == "abort"
    assert not window.devices.connected  # the instrument was closed (laser off) on the way out


def test_dualstage_without_a_command_opens_the_window_where_there_is_a_display(monkeypatch):
    opened = []
    monkeypatch.setattr(application, "run", lambda settings=None, relight=None: opened.append(settings) or 0)
    monkeypatch.setenv("DISPLAY", os.environ.get("DISPLAY", ":99"))
    assert cli.main([]) == 0
    assert opened == [None]


def test_dualstage_without_a_display_lists_the_commands_instead():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")}
    done = subprocess.run(
        [sys.executable, "-m", "dualstage.app.cli.main"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0
    assert "scan" in done.stdout and "gui" in done.stdout
    assert "no display" in done.stderr
    refused = subprocess.run(
        [sys.executable, "-m", "dualstage.app.cli.main", "gui"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert refused.returncode == 2
    assert refused.stderr.count("\n") == 1 and "xvfb-run" in refused.stderr


def test_gui_check_starts_the_toolkit_here():
    done = subprocess.run(
        [sys.executable, "-m", "dualstage.app.cli.main", "gui", "--check"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "ready" in done.stderr


def test_small_plan_is_what_the_helpers_say():
    assert SMALL_PLAN["rows"] * SMALL_PLAN["cols"] * len(SMALL_PLAN["exposures"]) == 48


def test_start_needs_a_connected_instrument_and_says_so(qtbot, window, tmp_path):
    set_plan(window, tmp_path / "scan")
    assert not window.scan_panel.start_button.isEnabled()
    assert "no instrument is connected" in window.scan_panel.start_button.toolTip()
    connect(qtbot, window)
    assert window.scan_panel.start_button.isEnabled()


def test_a_question_left_open_when_the_scan_ends_goes_away_and_quit_still_quits(qtbot, window, tmp_path):
    connect(qtbot, window)
    set_plan(window, tmp_path / "scan", rows=4, cols=8, block=[2, 4])
    window.start_scan()
    qtbot.waitUntil(lambda: window.session is not None and window.session.record.frames > 2, timeout=30_000)
    window.request_abort()  # asked, not answered
    qtbot.waitUntil(lambda: dialog("confirm-dialog") is not None, timeout=5_000)
    abort_box = dialog("confirm-dialog")
    wait_finished(qtbot, window)
    assert window.session.state is RunState.DONE  # nobody answered: the scan ran to its end
    assert not abort_box.isVisible()  # and the question about it is gone
    set_plan(window, tmp_path / "second", rows=8, cols=8, block=[2, 4])
    window.start_scan()
    qtbot.waitUntil(
        lambda: (
            window.session is not None
            and window.session.record.frames > 2
            and window.session.setup.dataset.path.name == "second"
        ),
        timeout=30_000,
    )
    window.close()  # asked, not answered, and the scan ends meanwhile: the window closes as asked
    qtbot.waitUntil(lambda: dialog("confirm-dialog") is not None, timeout=5_000)
    qtbot.waitUntil(lambda: not window.isVisible(), timeout=60_000)
    assert Dataset.open(tmp_path / "second").is_complete()


def test_after_an_abort_the_next_start_gets_a_new_dataset(qtbot, window, tmp_path):
    connect(qtbot, window)
    first = tmp_path / "scans" / "first"
    set_plan(window, first, rows=8, cols=8, block=[2, 4])
    window.start_scan()
    qtbot.waitUntil(lambda: window.session is not None and window.session.record.frames > 4, timeout=30_000)
    window.controller.abort()
    wait_finished(qtbot, window)
    proposed = window.scan_panel.output_path()
    assert proposed != first and proposed.parent == first.parent and not proposed.exists()
    window.start_scan()
    qtbot.waitUntil(lambda: window.session.setup.dataset.path == proposed, timeout=30_000)
    wait_finished(qtbot, window)
    assert Dataset.open(proposed).is_complete() and not Dataset.open(first).is_complete()


def test_the_mouse_wheel_scrolls_the_panel_and_leaves_the_plan_alone(qtbot, window):
    window.docks["scan"].raise_()
    rows = window.editor.inputs["rows"]
    before = rows.value()
    qtbot.waitExposed(rows)
    centre = rows.rect().center()
    event = QWheelEvent(
        QPointF(centre),
        QPointF(rows.mapToGlobal(centre)),
        QPoint(0, 0),
        QPoint(0, -120),
        Qt.MouseButton.NoButton,
        Qt.KeyboardModifier.NoModifier,
        Qt.ScrollPhase.NoScrollPhase,
        False,
    )
    QApplication.sendEvent(rows, event)
    assert rows.value() == before
    rows.setFocus()
    qtbot.waitUntil(rows.hasFocus, timeout=2_000)
    QApplication.sendEvent(rows, event)  # focused on purpose: the wheel steps it
    assert rows.value() == before - 1
