"""The instrument panel's entries: a galvo target typed whole and refused in view when out of range; the
exposure in the unit its size calls for."""

from __future__ import annotations

import pytest
from PySide6.QtCore import Qt

from .gui_helpers import connect

pytestmark = pytest.mark.gui


def _type(qtbot, box, text):
    box.setFocus()
    box.lineEdit().selectAll()
    qtbot.keyClicks(box.lineEdit(), text)


def test_a_galvo_target_outside_the_range_is_kept_whole_and_refused_in_view(qtbot, window):
    connected = connect(qtbot, window)
    panel = window.instrument_panel
    qtbot.waitUntil(lambda: window.device_tasks.pending == 0, timeout=10_000)
    start = connected.instrument.galvo.position()
    _type(qtbot, panel.galvo_x, "40000")
    assert panel.galvo_x.lineEdit().text() == "40000"  # not 4000: no digit dropped
    assert panel.galvo_x.value() == 40000
    limits = connected.instrument.galvo.limits
    problem = panel.position_problem.text()
    assert "40000" in problem and f"{limits.x_min} to {limits.x_max}" in problem
    assert panel.position_problem.isVisible()
    assert not panel.go_button.isEnabled()
    qtbot.keyClick(panel.galvo_x, Qt.Key.Key_Return)
    panel.jog(0, 1)  # a jog is refused too while x is out of range
    qtbot.waitUntil(lambda: window.device_tasks.pending == 0, timeout=10_000)
    assert connected.instrument.galvo.position() == start
    # the galvo's whole range is accepted
    _type(qtbot, panel.galvo_x, str(limits.x_max))
    _type(qtbot, panel.galvo_y, str(limits.y_min))
    assert panel.position_problem.text() == ""
    assert panel.go_button.isEnabled()
    qtbot.mouseClick(panel.go_button, Qt.MouseButton.LeftButton)
    target = (limits.x_max, limits.y_min)
    qtbot.waitUntil(lambda: str(target) in panel.readback_label.text(), timeout=10_000)
    assert connected.instrument.galvo.position() == target


def test_the_exposure_shows_in_the_unit_its_size_calls_for(qtbot, window):
    connected = connect(qtbot, window)
    panel = window.instrument_panel
    qtbot.waitUntil(lambda: window.device_tasks.pending == 0, timeout=10_000)
    panel.exposure.setValue(2e-4)
    assert panel.exposure.text() == "200 \u00b5s"
    _type(qtbot, panel.exposure, "500u")
    qtbot.keyClick(panel.exposure, Qt.Key.Key_Return)
    qtbot.waitUntil(lambda: connected.instrument.camera.exposure == pytest.approx(5e-4), timeout=10_000)
    assert panel.exposure.text() == "500 \u00b5s"
    panel.exposure.stepBy(1)  # the arrows double it
    assert panel.exposure.value() == pytest.approx(1e-3)
    assert panel.exposure.text() == "1 ms"
