"""The fisheye monitor, the bounce monitor and the progress image: real widgets fed real simulator frames."""

import math
import re

import numpy as np
import pyqtgraph as pg
import pytest
from PySide6.QtCore import QEvent, QPointF, Qt
from PySide6.QtGui import QMouseEvent
from PySide6.QtWidgets import QApplication

from dualstage.app.models.fisheye_overlay import direction_grid, overlay_rgba, pixel_direction_readout
from dualstage.app.qt.bounce_monitor import QtBounceMonitor, percent_text, si_value, three_significant
from dualstage.app.qt.fisheye_monitor import LUMINANCE_WEIGHTS, QtFisheyeMonitor
from dualstage.app.qt.progress_image import UNSCANNED_RGB, QtProgressImage
from dualstage.instrument.calibration import calibration_from_dict
from dualstage.instrument.plugin import PluginKind
from dualstage.instrument.registry import PluginRegistry
from dualstage.processing.fisheye import direction_to_pixel

pytestmark = pytest.mark.gui
BLACK, SATURATION = 64.0, 4064.0


@pytest.fixture(scope="module")
def stage():
    """The virtual stage's calibration and two frames with the laser on, the second with saturated pixels."""
    registry = PluginRegistry()
    options = {"virtual-stage": {"scene": "glossy-sphere"}}
    instrument = registry.build_instrument("virtual-stage", options=options)
    calibration = calibration_from_dict(
        registry.spec("virtual-stage", PluginKind.INSTRUMENT).extras["calibration"](instrument)
    )
    instrument.connect()
    try:
        instrument.laser.set_enabled(True)
        frames = []
        for x, y in [(-9000, 4000), (3000, 2000)]:
            instrument.galvo.move(x, y)
            frames.append(instrument.camera.grab().image)
    finally:
        instrument.close()
    assert calibration.camera.saturation_dn == SATURATION and calibration.camera.black_level_dn == BLACK
    return calibration, frames


@pytest.fixture
def monitor(qtbot, stage):
    widget = QtFisheyeMonitor(stage[0])
    qtbot.addWidget(widget)
    assert widget.scale_combo.currentText() == "log"  # the default; the tests below start from linear
    widget.scale_combo.setCurrentText("linear")
    widget.resize(900, 700)
    widget.show()
    qtbot.waitExposed(widget)
    return widget


def _viewport_point(graphics, view, row, col):
    """Viewport pixel of continuous image coordinates (row, col) shown in ``view``."""
    return graphics.mapFromScene(view.mapViewToScene(QPointF(col, row)))


def _hover(qtbot, graphics, view, row, col):
    """Move the mouse over image coordinates (row, col) of ``view``: a mouse-move event to the viewport."""
    # QTest.mouseMove warps the X pointer and the motion comes back asynchronously, or not at all when the
    # pointer is already there; an event sent to the viewport takes the same path (view, scene, our slot).
    # pyqtgraph's scene drops moves closer together than 1 / mouseRateLimit seconds: wait that out.
    qtbot.wait(int(1000 / pg.getConfigOption("mouseRateLimit")) + 5)
    point = QPointF(_viewport_point(graphics, view, row, col))
    global_point = QPointF(graphics.viewport().mapToGlobal(point.toPoint()))
    event = QMouseEvent(
        QEvent.Type.MouseMove,
        point,
        global_point,
        Qt.MouseButton.NoButton,
        Qt.MouseButton.NoButton,
        Qt.KeyboardModifier.NoModifier,
    )
    QApplication.sendEvent(graphics.viewport(), event)


def _show(monitor, frame):
    monitor.show_frame(frame, exposure_s=0.01, black_dn=BLACK, saturation_dn=SATURATION)


def test_frame_is_shown_black_subtracted_on_linear_log_and_false_colour_scales(monitor, stage):
    frame = stage[1][0]
    linear = np.maximum(frame.astype(np.float64) - BLACK, 0.0)
    _show(monitor, frame)
    np.testing.assert_array_equal(monitor.image_item.image, linear)
    monitor.scale_combo.setCurrentText("log")
    np.testing.assert_allclose(monitor.image_item.image, np.log10(1.0 + linear), rtol=1e-6)
    monitor.false_colour_box.setChecked(True)
    luminance = linear @ LUMINANCE_WEIGHTS.astype(np.float64)
    np.testing.assert_allclose(monitor.image_item.image, np.log10(1.0 + luminance), rtol=1e-5, atol=1e-6)
    assert not monitor.histogram.gradient.isLookupTrivial()  # a colour map, not grey
    monitor.false_colour_box.setChecked(False)
    assert monitor.histogram.gradient.isLookupTrivial()


def test_user_levels_survive_new_frames_until_auto_levels(monitor, stage):
    first, second = stage[1]
    _show(monitor, first)
    low, high = monitor.image_item.getLevels()
    assert (low, high) == (0.0, pytest.approx(float(np.max(first[::3, ::3]) - BLACK)))
    monitor.histogram.setLevels(10.0, 20.0)  # what dragging the histogram's region does
    _show(monitor, second)
    np.testing.assert_allclose(monitor.image_item.getLevels(), (10.0, 20.0))
    monitor.auto_levels_button.click()
    assert tuple(monitor.image_item.getLevels())[1] == pytest.approx(SATURATION - BLACK)


def test_saturated_overlay_marks_exactly_the_saturated_pixels(monitor, stage):
    frame = stage[1][1]
    saturated = np.any(frame >= SATURATION, axis=2)
    assert 0 < saturated.sum() < 0.2 * saturated.size
    _show(monitor, frame)
    np.testing.assert_array_equal(monitor.saturation_item.image.astype(bool), saturated)
    monitor.saturation_item.render()
    qimage = monitor.saturation_item.qimage
    row, col = np.argwhere(saturated)[0]
    assert qimage.pixelColor(int(col), int(row)).getRgb() == (255, 0, 0, 255)
    row, col = np.argwhere(~saturated)[0]
    assert qimage.pixelColor(int(col), int(row)).alpha() == 0
    monitor.saturation_box.setChecked(False)
    assert not monitor.saturation_item.isVisible()


def test_grid_and_mask_toggles(monitor, stage):
    calibration = stage[0]
    fisheye = calibration.fisheye_calibration()
    lines = direction_grid(fisheye)
    assert len(monitor.grid_curves) == len(lines) == 17
    x, y = monitor.grid_curves[-1].getData()
    np.testing.assert_array_equal(x, lines[-1].cols)
    np.testing.assert_array_equal(y, lines[-1].rows)
    expected = overlay_rgba(fisheye, calibration.ports(), calibration.sphere.object_radius)
    np.testing.assert_array_equal(monitor.overlay_item.image, expected)
    assert all(c.isVisible() for c in monitor.grid_curves) and monitor.overlay_item.isVisible()
    monitor.grid_box.setChecked(False)
    assert not any(c.isVisible() for c in monitor.grid_curves)
    monitor.masks_box.setChecked(False)
    assert not monitor.overlay_item.isVisible() and not monitor.port_scatter.isVisible()
    monitor.grid_box.setChecked(True)
    monitor.set_calibration(None)
    assert monitor.grid_curves == [] and monitor.overlay_item.image is None


def _readout_at(qtbot, monitor, row, col):
    _hover(qtbot, monitor.graphics, monitor.view, row, col)
    return monitor.readout_label.text()


def test_cursor_readout_names_direction_and_value(qtbot, monitor, stage):
    calibration, frames = stage
    fisheye = calibration.fisheye_calibration()
    _show(monitor, frames[1])
    a, e = math.radians(60.0), math.radians(30.0)
    direction = [math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)]
    row, col = direction_to_pixel(fisheye, direction)
    text = _readout_at(qtbot, monitor, float(row), float(col))
    match = re.fullmatch(
        r"azimuth (\S+)°, elevation (\S+)°, value \((\d+), (\d+), (\d+)\) DN \[row (\d+), col (\d+)\]", text
    )
    assert match, text
    azimuth, elevation = float(match[1]), float(match[2])
    # the mouse lands within a screen pixel (< 1 image pixel here) of the target: near elevation 30 one image
    # pixel is at most 4/R rad of elevation and 1/(r R) of azimuth
    assert abs(azimuth - 60.0) < math.degrees(1.0 / (0.7 * fisheye.radius)) + 0.05
    assert abs(elevation - 30.0) < math.degrees(4.0 / fisheye.radius) + 0.05
    i, j = int(match[6]), int(match[7])
    assert abs(i - row) <= 1.5 and abs(j - col) <= 1.5
    assert tuple(int(match[k]) for k in (3, 4, 5)) == tuple(int(v) for v in frames[1][i, j])
    assert _readout_at(qtbot, monitor, 2.0, 2.0).startswith("outside the image circle")


def test_click_picks_the_fisheye_pixel(qtbot, monitor, stage):
    fisheye = stage[0].fisheye_calibration()
    _show(monitor, stage[1][0])
    assert monitor.picked_pixel() is None
    target = (120.5, 260.5)
    point = _viewport_point(monitor.graphics, monitor.view, *target)
    with qtbot.waitSignal(monitor.direction_picked, timeout=2000) as blocker:
        qtbot.mouseClick(monitor.graphics.viewport(), Qt.MouseButton.LeftButton, pos=point)
    row, col = blocker.args
    assert (row, col) == (int(row), int(col)) == monitor.picked_pixel()  # a pixel index
    assert abs(row + 0.5 - target[0]) <= 1.0 and abs(col + 0.5 - target[1]) <= 1.0
    x, y = monitor.pick_marker.getData()
    assert (y[0], x[0]) == (row + 0.5, col + 0.5)
    assert pixel_direction_readout(fisheye, 2.0, 2.0) is None
    corner = _viewport_point(monitor.graphics, monitor.view, 2.0, 2.0)
    with qtbot.assertNotEmitted(monitor.direction_picked):
        qtbot.mouseClick(monitor.graphics.viewport(), Qt.MouseButton.LeftButton, pos=corner)
    assert monitor.picked_pixel() == (int(row), int(col))


def test_bounce_monitor_plots_series_and_shows_last_values_large(qtbot):
    widget = QtBounceMonitor()
    qtbot.addWidget(widget)
    widget.show()
    n = 100_000
    frame = np.arange(n)
    l_avg = np.column_stack([np.linspace(1, 1000, n), np.linspace(2, 1200, n), np.linspace(3, 1400, n)])
    saturated = np.full(n, 0.0123)
    fps = np.full(n, 19.87)
    dropped = np.arange(n) // 20_000
    widget.update_series(frame=frame, l_avg=l_avg, saturated=saturated, fps=fps, dropped=dropped, rho=0.33)
    assert widget.l_avg_label.text() == "1.20 k"  # DN/s, the unit is in the column's title
    assert widget.bounce_label.text() == "396"
    assert widget.saturated_label.text() == "1.23"  # %
    assert widget.fps_label.text() == "19.9"
    assert widget.dropped_label.text() == "4"
    font = widget.l_avg_label.font()
    assert font.bold() and font.pointSize() >= 1.6 * QApplication.font().pointSize()  # readable from afar
    np.testing.assert_array_equal(widget.l_avg_curves[1].getOriginalDataset()[1], l_avg[:, 1])
    np.testing.assert_allclose(widget.bounce_curves[2].getOriginalDataset()[1], 0.33 * l_avg[:, 2])
    widget.update_series(
        frame=frame, l_avg=l_avg, saturated=saturated, fps=fps, dropped=dropped, rho=(0.3, 0.3, 0.39)
    )  # the calibration's albedo is per channel
    assert widget.bounce_label.text() == f"{(0.3 * 1000 + 0.3 * 1200 + 0.39 * 1400) / 3:.0f}"
    np.testing.assert_allclose(widget.bounce_curves[2].getOriginalDataset()[1], 0.39 * l_avg[:, 2])
    widget.clear()
    assert widget.l_avg_label.text() == "—"
    x, _ = widget.l_avg_curves[0].getOriginalDataset()
    assert x is None or x.size == 0


@pytest.mark.parametrize(
    ("value", "text"),
    [(1234.0, "1230"), (4.5, "4.50"), (0.0123, "0.0123"), (1.5e7, "1.50e+07"), (math.nan, "—")],
)
def test_three_significant_digits(value, text):
    assert three_significant(value) == text


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (396.0, "396"),
        (999.4, "999"),
        (1200.0, "1.20 k"),
        (1.5e7, "15.0 M"),
        (2.5e9, "2.50 G"),
        (math.inf, "—"),
    ],
)
def test_si_values_stay_short(value, text):
    assert si_value(value) == text


@pytest.mark.parametrize("scale", ["log", "linear"])
def test_progress_image_greys_unscanned_cells_and_orders_the_rest(qtbot, scale):
    widget = QtProgressImage()
    qtbot.addWidget(widget)
    widget.resize(500, 500)
    widget.show()
    qtbot.waitExposed(widget)
    widget.scale_combo.setCurrentText(scale)
    values = np.full((6, 8), np.nan)
    ramp = np.geomspace(1e-3, 1e3, 32) if scale == "log" else np.linspace(0.5, 100.0, 32)
    values[:4] = np.random.default_rng(1).permutation(ramp).reshape(4, 8)
    values[4, :3] = [5.0, -1.0, 0.0]  # the scan line, part way along
    widget.update_image(values, title="energy, pass 1")
    assert widget.title_label.text() == "energy, pass 1"
    shown = widget.image_item.image
    finite = np.isfinite(values)
    assert np.all(shown[~finite] == UNSCANNED_RGB)
    grey = shown[finite]
    assert np.all(grey == grey[:, :1])  # neutral
    order = np.argsort(values[finite], kind="stable")
    assert np.all(np.diff(grey[order, 0].astype(int)) >= 0)
    assert grey[order[0], 0] == 0 and grey[order[-1], 0] == 255
    midway = grey[order[5:-5], 0]  # inside the percentile levels the ramp is strictly increasing
    assert np.all(np.diff(midway.astype(int)) > 0)


def test_progress_image_mode_and_readout(qtbot):
    widget = QtProgressImage()
    qtbot.addWidget(widget)
    widget.resize(500, 500)
    widget.show()
    qtbot.waitExposed(widget)
    values = np.full((4, 5), np.nan)
    values[:2] = np.arange(10.0).reshape(2, 5) + 1.0
    widget.update_image(values, title="t")
    with qtbot.waitSignal(widget.mode_changed, timeout=1000) as blocker:
        widget.mode_combo.setCurrentIndex(1)
    assert blocker.args == ["direction"] and widget.mode() == "direction"
    _hover(qtbot, widget.graphics, widget.view, 1.5, 2.5)
    assert widget.readout_label.text() == "row 1, col 2: 8"
    _hover(qtbot, widget.graphics, widget.view, 3.5, 0.5)
    assert widget.readout_label.text() == "row 3, col 0: not yet scanned"


def test_a_mono_float_frame_and_its_readout(qtbot, monitor):
    frame = np.random.default_rng(2).uniform(0.0, 1000.0, size=(384, 384))
    frame[190, 193] = 5000.0
    _show(monitor, frame)
    # float32 display: half an ulp at 1000 DN (3e-5) for the frame and again for the difference
    np.testing.assert_allclose(monitor.image_item.image, np.maximum(frame - BLACK, 0.0), rtol=0, atol=1.5e-4)
    np.testing.assert_array_equal(monitor.saturation_item.image.astype(bool), frame >= SATURATION)
    text = _readout_at(qtbot, monitor, 190.5, 193.5)
    assert re.search(r"elevation -8\d\.\d°, value 5000 DN \[row 190, col 193\]$", text), text


def test_bounce_monitor_names_the_exposure_and_marks_where_each_pass_begins(qtbot):
    widget = QtBounceMonitor()
    qtbot.addWidget(widget)
    n = 30
    exposure = np.repeat([2e-6, 5e-4, 4e-3], 10)
    series = {
        "frame": np.arange(n),
        "l_avg": np.ones((n, 3)),
        "saturated": np.zeros(n),
        "fps": np.ones(n),
        "dropped": np.zeros(n),
        "rho": 0.3,
    }
    widget.update_series(**series, exposure=exposure, exposure_index=np.repeat([0, 1, 2], 10), passes=3)
    assert widget.exposure_label.text() == "newest frame: exposure 4 ms, pass 3 of 3"
    assert [line.value() for line in widget._pass_lines] == [10.0, 20.0]
    point = np.tile([0, 1, 2], 10)  # a bracket at every point: no passes
    widget.update_series(**series, exposure=np.tile([2e-6, 5e-4, 4e-3], 10), exposure_index=point)
    assert widget.exposure_label.text() == "newest frame: exposure 4 ms"
    assert widget._pass_lines == []
    widget.clear()
    assert widget.exposure_label.text() == "" and widget._pass_lines == []


@pytest.mark.parametrize(
    ("value", "text"), [(0.0, "0"), (0.004, "<0.01"), (0.0234, "0.023"), (12.34, "12.3")]
)
def test_percentages_stay_short(value, text):
    assert percent_text(value) == text
