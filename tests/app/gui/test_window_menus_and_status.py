"""The main window's menus, status bar, the bounce-light plots' room, and the bounce-light monitor on the
live view (issue 20, item 7)."""

import numpy as np
import pytest

from dualstage.app.qt.bounce_monitor import NO_VALUE, PLOT_MIN_HEIGHT, QtBounceMonitor
from dualstage.app.qt.elided_label import QtElidedLabel

from .gui_helpers import connect

pytestmark = pytest.mark.gui


def _menu_of(window, key):
    action = window.actions_by_key[key]
    menus = [a.menu() for a in window.menuBar().actions() if a.menu() is not None]
    return next(m.title() for m in menus if action in m.actions())


def test_connect_sits_in_the_instrument_menu_with_calibrate(window):
    assert _menu_of(window, "connect") == "&Instrument"
    assert _menu_of(window, "calibrate") == "&Instrument"
    assert _menu_of(window, "start") == "&Scan"
    texts = [a.text() for a in window.menuBar().actions()[1].menu().actions()]
    mnemonics = [t[t.index("&") + 1].lower() for t in texts if "&" in t]
    assert len(mnemonics) == len(set(mnemonics)), texts  # one Alt key per command


def test_a_long_path_in_the_status_bar_is_shortened_in_the_middle_with_all_of_it_in_the_tooltip(qtbot):
    label = QtElidedLabel()
    qtbot.addWidget(label)
    label.resize(200, 20)
    label.show()
    path = "/very/long/folder/of/scans/on/the/lab/disk/" + "x" * 40 + "/scan-20250101-120000"
    label.setText(f"scanning into {path}")
    shown = label.shown_text()
    assert "\N{HORIZONTAL ELLIPSIS}" in shown and shown.startswith("scanning")
    assert shown.endswith("120000")
    assert label.toolTip() == f"scanning into {path}" == label.text()
    label.resize(1400, 20)
    assert label.shown_text() == label.text()


def test_the_window_status_bar_elides_its_paths(window):
    assert isinstance(window.scan_status, QtElidedLabel)
    assert isinstance(window.disk_status, QtElidedLabel)


def test_the_bounce_plots_have_room_and_units(qtbot):
    widget = QtBounceMonitor()
    qtbot.addWidget(widget)
    for key, units in (("bounce", "DN/s"), ("saturated", "%"), ("fps", "frames/s"), ("dropped", "frames")):
        plot = widget.plots[key]
        assert plot.minimumHeight() >= PLOT_MIN_HEIGHT >= 90
        axis = plot.getAxis("left")
        assert units in (axis.labelUnits, axis.labelText)
    assert widget.graphics.minimumHeight() >= 4 * PLOT_MIN_HEIGHT


def test_the_bounce_monitor_follows_the_live_view_outside_scans(qtbot, window):
    connect(qtbot, window)
    panel = window.instrument_panel
    panel.laser_on.setChecked(True)
    panel.live_box.setChecked(True)
    qtbot.waitUntil(
        lambda: window.monitors.live is not None and window.monitors.live.frames >= 5, timeout=10_000
    )
    qtbot.waitUntil(
        lambda: np.isfinite(window.monitors.live.series().l_avg).all(axis=1).any(), timeout=10_000
    )
    qtbot.waitUntil(lambda: window.bounce.l_avg_label.text() not in ("", NO_VALUE), timeout=10_000)
    curve = window.bounce.fps_curve
    qtbot.waitUntil(lambda: curve.getData()[0] is not None and len(curve.getData()[0]) > 0, timeout=10_000)
    assert window.bounce.exposure_label.text().startswith("newest frame: exposure")
    panel.live_box.setChecked(False)
    panel.laser_on.setChecked(False)
