"""The relighting window on a real processed dataset: the GPU preview in a QOpenGLWidget under Xvfb (GLX,
Mesa llvmpipe), turned by a simulated mouse drag and by keys, replaced by the exact relight at rest; the
panel's settings; exports."""

from __future__ import annotations

import logging
import math
import threading

import numpy as np
import pytest
from PySide6.QtCore import QMimeData, QPoint, QPointF, Qt, QUrl
from PySide6.QtGui import QDropEvent
from PySide6.QtWidgets import QApplication, QMainWindow

from dualstage.app.models.arcball import axis_angle_matrix, drag_rotation
from dualstage.app.models.preview_exposure import preview_exposure_ev
from dualstage.app.qt import application
from dualstage.app.qt.main_window import QtMainWindow
from dualstage.app.qt.preview_window import QtPreviewWindow
from dualstage.instrument.environment import EnvironmentMap
from dualstage.instrument.process_dataset import process_dataset
from dualstage.instrument.relight_dataset import relight_dataset
from dualstage.processing import tonemap
from dualstage.processing.envmap import builtin_envmap, read_alpha, read_envmap, write_envmap

from ...virtual_datasets import record

pytestmark = pytest.mark.gui


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """An 8 x 8 noiseless glossy-ball scan, processed (with its preview cache)."""
    scan, _ = record(
        tmp_path_factory.mktemp("preview") / "scan",
        rows=8,
        cols=8,
        scene="glossy-sphere",
        camera={"noise": False},
    )
    process_dataset(scan.path)
    return scan.path


@pytest.fixture
def window(qtbot, dataset):
    win = QtPreviewWindow(dataset)
    qtbot.addWidget(win)
    win.show()
    qtbot.waitExposed(win)
    qtbot.waitUntil(lambda: win.gl is not None and win.gl.frames > 0, timeout=20_000)
    assert not win.gl.gl_error
    win.view.refine_after_s = 0.5
    qtbot.waitUntil(lambda: win.view.showing_exact, timeout=20_000)  # the first pose, refined
    return win


def _scan_pixels(gl):
    """The displayed colour (R, C, 3) uint8 at the centre of every scan pixel's square on screen."""
    image = gl.grabFramebuffer()
    x, y, w, h = gl.viewport_rect()
    ratio = gl.devicePixelRatio()
    rows, cols = gl.foreground.shape
    out = np.zeros((rows, cols, 3), dtype=np.uint8)
    height = image.height()
    for r in range(rows):
        for c in range(cols):
            px = int((x + (c + 0.5) * w / cols) / ratio)
            py = int((height * ratio - (y + h) + (r + 0.5) * h / rows) / ratio)
            colour = image.pixelColor(px, py)
            out[r, c] = (colour.red(), colour.green(), colour.blue())
    return out


def _exact(window, rotation):
    """The exact relight the window shows: the dataset has its matte, so background and spots are sharp."""
    env = window.environment.rotated(rotation)
    return relight_dataset(window.dataset, env, background="sharp", delta="sharp")


def _exact_display(window, rotation, **kwargs):
    image = _exact(window, rotation) * 2.0**window.view.exposure_ev
    return tonemap.to_display_8bit(np.maximum(image, 0.0), **kwargs)


def test_a_shift_drag_turns_the_environment_by_the_arc_and_the_exact_image_replaces_the_preview(
    qtbot, window
):
    gl = window.gl
    before = _scan_pixels(gl)
    np.testing.assert_allclose(before, _exact_display(window, window.view.rotation), atol=1)
    start_rotation = window.view.rotation.copy()
    centre = QPoint(gl.width() // 2, gl.height() // 2)
    quarter = min(gl.width(), gl.height()) // 4  # half the arcball's radius: 30 degrees
    window.view.refine_after_s = 2.0  # time to look at the preview before the exact image comes
    qtbot.mousePress(gl, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.ShiftModifier, pos=centre)
    for step in range(1, 5):
        qtbot.mouseMove(gl, QPoint(centre.x() + step * quarter // 4, centre.y()))
    qtbot.mouseRelease(gl, Qt.MouseButton.LeftButton, pos=QPoint(centre.x() + quarter, centre.y()))
    turn = window.view.rotation @ start_rotation.T
    angle = math.degrees(math.acos(np.clip((np.trace(turn) - 1) / 2, -1, 1)))
    expected = math.degrees(math.asin(quarter / (min(gl.width(), gl.height()) / 2)))
    assert angle == pytest.approx(expected, abs=0.5)  # pixels are whole numbers
    axis = np.array([turn[2, 1] - turn[1, 2], turn[0, 2] - turn[2, 0], turn[1, 0] - turn[0, 1]])
    np.testing.assert_allclose(axis / np.linalg.norm(axis), window.view.frame.up, atol=1e-6)
    # the same as one drag over the whole way (the arcball's steps compose about the same axis)
    whole = drag_rotation(
        (centre.x(), centre.y()),
        (centre.x() + quarter, centre.y()),
        (gl.width(), gl.height()),
        window.view.frame,
    )
    np.testing.assert_allclose(turn, whole, atol=1e-9)
    assert not window.view.showing_exact
    moving = _scan_pixels(gl)
    assert np.abs(moving.astype(int) - before.astype(int)).mean() > 3  # the image changed
    exact_after = _exact_display(window, window.view.rotation)
    # the GPU preview of the new pose is close to its exact relight (docs/preview.md figures)
    assert np.abs(moving.astype(int) - exact_after.astype(int)).mean() < 3
    qtbot.waitUntil(lambda: window.view.showing_exact, timeout=30_000)
    assert window.mode_label.text() == "showing: exact relight"
    np.testing.assert_allclose(_scan_pixels(gl), exact_after, atol=1)


def _drag(qtbot, gl, start, end, steps=4):
    qtbot.mousePress(gl, Qt.MouseButton.LeftButton, pos=start)
    for step in range(1, steps + 1):
        x = start.x() + (end.x() - start.x()) * step // steps
        y = start.y() + (end.y() - start.y()) * step // steps
        qtbot.mouseMove(gl, QPoint(x, y))
    qtbot.mouseRelease(gl, Qt.MouseButton.LeftButton, pos=end)


def _axis_angle(turn):
    """(unit axis, degrees) of a rotation matrix."""
    axis = np.array([turn[2, 1] - turn[1, 2], turn[0, 2] - turn[2, 0], turn[1, 0] - turn[0, 1]])
    angle = math.degrees(math.acos(np.clip((np.trace(turn) - 1) / 2, -1, 1)))
    return axis / np.linalg.norm(axis), angle


def test_a_plain_drag_is_a_turntable_across_yaw_and_up_and_down_pitch(qtbot, window):
    gl = window.gl
    window.view.refine_after_s = 30.0  # no exact relight in the middle
    centre = QPoint(gl.width() // 2, gl.height() // 2)
    short = min(gl.width(), gl.height())
    window.angle_boxes[1].setValue(20.0)  # a pitch already, so that a free turn would change it
    yaw, pitch, roll = window.view.euler_deg()
    before = window.view.rotation.copy()
    _drag(qtbot, gl, centre, QPoint(centre.x() + short // 4, centre.y()))  # across: yaw only
    after = window.view.euler_deg()
    assert after[1:] == pytest.approx((pitch, roll), abs=1e-6)
    assert after[0] - yaw == pytest.approx(45.0, abs=0.5)  # 180 degrees for the shorter side
    axis, angle = _axis_angle(window.view.rotation @ before.T)
    np.testing.assert_allclose(axis, (0.0, 0.0, 1.0), atol=1e-9)  # about the world's up
    np.testing.assert_allclose([b.value() for b in window.angle_boxes], after, atol=0.05)  # the panel
    before = window.view.rotation.copy()
    _drag(qtbot, gl, centre, QPoint(centre.x(), centre.y() + short // 6))  # up and down: the view's pitch
    axis, angle = _axis_angle(window.view.rotation @ before.T)
    np.testing.assert_allclose(axis, window.view.frame.right, atol=1e-9)
    assert angle == pytest.approx(30.0, abs=0.5)


def test_it_opens_and_changes_map_automatically_exposed(qtbot, window):
    data = window.data
    opening = preview_exposure_ev(data, window.environment, np.eye(3), background=True)
    assert opening < -1.0  # the default 0 EV would be much too bright here
    assert window.exposure_box.value() == pytest.approx(opening, abs=0.005)
    exact = relight_dataset(window.dataset, window.environment)
    assert opening == pytest.approx(tonemap.auto_exposure_ev(exact), abs=0.25)  # the preview is close
    window.angle_boxes[0].setValue(30.0)
    window.exposure_box.setValue(opening - 1.0)  # by hand: holds until the next map
    window.env_combo.setCurrentIndex(window.env_combo.findData("builtin:white"))
    qtbot.waitUntil(lambda: window.environment_spec == "builtin:white", timeout=10_000)
    white = preview_exposure_ev(data, window.environment, window.view.rotation, background=True)
    assert abs(white - opening) > 0.25
    assert window.exposure_box.value() == pytest.approx(white, abs=0.005)
    assert window.view.exposure_ev == pytest.approx(white, abs=0.005)


def test_gui_relight_opens_the_relighting_window_alone(qtbot, dataset):
    before = set(QApplication.topLevelWidgets())
    win = application.first_window(relight=dataset)
    qtbot.addWidget(win)
    qtbot.waitExposed(win)
    shown = [w for w in QApplication.topLevelWidgets() if w.isVisible() and w not in before]
    assert isinstance(win, QtPreviewWindow)
    assert [w for w in shown if isinstance(w, QMainWindow)] == [win]
    assert not any(isinstance(w, QtMainWindow) for w in QApplication.topLevelWidgets() if w.isVisible())


def test_keys_and_angles_turn_it_and_the_panel_follows(qtbot, window):
    gl = window.gl
    gl.setFocus()
    before = window.view.rotation.copy()
    qtbot.keyClick(gl, Qt.Key.Key_Right)  # 5 degrees about the view's up
    five = axis_angle_matrix(window.view.frame.up, math.radians(5))
    np.testing.assert_allclose(window.view.rotation, five @ before, atol=1e-12)
    qtbot.keyClick(gl, Qt.Key.Key_PageUp, Qt.KeyboardModifier.ShiftModifier)  # 1 degree about the view axis
    np.testing.assert_allclose(
        window.view.rotation,
        axis_angle_matrix(window.view.frame.back, math.radians(1))
        @ axis_angle_matrix(window.view.frame.up, math.radians(5))
        @ before,
        atol=1e-12,
    )
    # the boxes show the pose
    np.testing.assert_allclose([b.value() for b in window.angle_boxes], window.view.euler_deg(), atol=0.05)
    for box, value in zip(window.angle_boxes, (40.0, -10.0, 5.0), strict=True):
        box.setValue(value)
    np.testing.assert_allclose(window.view.euler_deg(), (40.0, -10.0, 5.0), atol=1e-6)
    qtbot.waitUntil(lambda: window.view.showing_exact, timeout=30_000)
    np.testing.assert_allclose(_scan_pixels(gl), _exact_display(window, window.view.rotation), atol=1)


def test_exposure_tone_curve_background_and_environment(qtbot, window, tmp_path):
    gl = window.gl
    base = _scan_pixels(gl).astype(int)
    window.exposure_box.setValue(window.exposure_box.value() - 2.0)
    assert (_scan_pixels(gl).astype(int) <= base).all() and (_scan_pixels(gl).astype(int) < base).any()
    window.exposure_box.setValue(0.0)
    window.tonemap_combo.setCurrentIndex(window.tonemap_combo.findData("filmic"))
    exact = _exact(window, window.view.rotation)
    filmic = np.round(tonemap.filmic_encode(np.maximum(exact, 0.0)) * 255)
    np.testing.assert_allclose(_scan_pixels(gl), filmic, atol=1)
    window.tonemap_combo.setCurrentIndex(window.tonemap_combo.findData("srgb"))
    background = ~gl.foreground
    assert background.any()  # the corners see past the ball
    window.background_box.setChecked(False)
    shown = _scan_pixels(gl)
    assert (shown[background] == 0).all() and shown[gl.foreground].any()
    window.background_box.setChecked(True)
    # the environment chooser, then a map file dropped on the window
    window.env_combo.setCurrentIndex(window.env_combo.findData("builtin:studio"))
    # made and relit for its EV in a worker: seconds on llvmpipe, more on a busy machine
    qtbot.waitUntil(lambda: window.environment_spec == "builtin:studio", timeout=30_000)
    assert not window.auto_exposure_button.isEnabled()  # the old map's exact image is gone
    qtbot.waitUntil(lambda: window.view.showing_exact, timeout=30_000)
    assert window.auto_exposure_button.isEnabled()
    studio = EnvironmentMap.load("builtin:studio", size=512).rotated(window.view.rotation)
    np.testing.assert_allclose(
        _scan_pixels(gl),
        tonemap.to_display_8bit(
            np.maximum(relight_dataset(window.dataset, studio, background="sharp", delta="sharp"), 0),
            exposure_ev=window.view.exposure_ev,
        ),
        atol=1,
    )
    dropped = tmp_path / "probe.exr"
    write_envmap(dropped, builtin_envmap("orientation", size=64))
    mime = QMimeData()
    mime.setUrls([QUrl.fromLocalFile(str(dropped))])
    event = QDropEvent(
        QPointF(10, 10),
        Qt.DropAction.CopyAction,
        mime,
        Qt.MouseButton.NoButton,
        Qt.KeyboardModifier.NoModifier,
    )
    window.dropEvent(event)  # what Qt calls on a drop (xdotool cannot drag a file under Xvfb)
    assert event.isAccepted()
    qtbot.waitUntil(lambda: window.environment_spec == str(dropped), timeout=10_000)
    assert window.env_label.text() == "probe.exr"


def test_auto_exposure_sets_the_ev_from_the_exact_relight_as_shown(qtbot, window):
    gl = window.gl
    assert window.auto_exposure_button.isEnabled()  # the first pose is refined
    exact = _exact(window, window.view.rotation)
    qtbot.mouseClick(window.auto_exposure_button, Qt.MouseButton.LeftButton)
    expected = tonemap.auto_exposure_ev(exact)
    assert expected != pytest.approx(0.0, abs=0.1)  # the default would not do
    assert window.exposure_box.value() == pytest.approx(expected, abs=0.005)  # the box has 2 decimals
    np.testing.assert_allclose(_scan_pixels(gl), _exact_display(window, window.view.rotation), atol=1)
    # without the backdrop only the object's pixels count
    window.background_box.setChecked(False)
    qtbot.mouseClick(window.auto_exposure_button, Qt.MouseButton.LeftButton)
    assert window.exposure_box.value() == pytest.approx(
        tonemap.auto_exposure_ev(exact * gl.foreground[..., None]), abs=0.005
    )


def test_exports_are_exact(qtbot, window, tmp_path):
    still = tmp_path / "still.exr"
    window.save_still(still)
    qtbot.waitUntil(still.exists, timeout=30_000)
    qtbot.waitUntil(window.still_button.isEnabled, timeout=10_000)
    posed = window.environment.rotated(window.view.rotation)
    # the still's background is sharp by default (the dataset has its matte): render's default
    expected = relight_dataset(window.dataset, posed, background="sharp", delta="sharp")
    np.testing.assert_allclose(read_envmap(still), np.maximum(expected, 0), rtol=1e-6, atol=1e-9)
    window.still_background_combo.setCurrentIndex(
        [window.still_background_combo.itemData(i) for i in range(3)].index("none")
    )
    alone = tmp_path / "alone.exr"
    window.save_still(alone)
    qtbot.waitUntil(alone.exists, timeout=30_000)
    qtbot.waitUntil(window.still_button.isEnabled, timeout=10_000)
    expected = relight_dataset(window.dataset, posed, background="none", delta="sharp")
    np.testing.assert_allclose(read_envmap(alone), np.maximum(expected, 0), rtol=1e-6, atol=1e-9)
    assert read_alpha(alone) is not None  # the matte, for a compositor
    frames = tmp_path / "turn_%02d.exr"
    window.save_turntable(frames, 3)
    assert window.export_progress.isVisible()
    qtbot.waitUntil(
        lambda: (tmp_path / "turn_02.exr").exists() and window.turntable_button.isEnabled(), timeout=60_000
    )
    assert "turn_%02d.exr written" in window.export_label.text()
    # a turntable's frames carry no matte: with "none" chosen they are drawn sharp; the first is the pose
    first = relight_dataset(window.dataset, posed, background="sharp", delta="sharp")
    np.testing.assert_allclose(
        read_envmap(tmp_path / "turn_00.exr"), np.maximum(first, 0), rtol=1e-5, atol=1e-7
    )


def test_closing_the_window_while_an_exact_relight_runs_is_silent(qtbot, dataset, monkeypatch, caplog):
    from dualstage.app.qt import preview_window  # noqa: PLC0415 - the module whose relight is slowed

    release, started = threading.Event(), threading.Event()

    def slow_relight(*args, **kwargs):
        started.set()
        release.wait(20)
        return relight_dataset(*args, **kwargs)

    monkeypatch.setattr(preview_window, "relight_dataset", slow_relight)
    win = QtPreviewWindow(dataset)
    win.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
    win.show()
    qtbot.waitUntil(lambda: win.gl is not None and win.gl.frames > 0, timeout=20_000)
    win.view.refine_after_s = 0.0
    qtbot.waitUntil(started.is_set, timeout=20_000)
    tasks = win.tasks
    destroyed = []
    win.destroyed.connect(lambda: destroyed.append(True))
    win.close()
    qtbot.waitUntil(lambda: destroyed == [True], timeout=5_000)  # deleted while the relight runs
    with caplog.at_level(logging.DEBUG):
        release.set()
        tasks._pool.shutdown(wait=True)  # the worker has finished and emitted
        qtbot.wait(100)
    assert [r for r in caplog.records if r.levelno >= logging.WARNING] == []


def test_a_dataset_without_a_preview_cache_says_so(qtbot, tmp_path):
    scan, _ = record(tmp_path / "raw", rows=2, cols=2)
    win = QtPreviewWindow(scan.path)
    qtbot.addWidget(win)
    win.show()
    qtbot.waitUntil(lambda: "dualstage process" in win.status.text(), timeout=10_000)
    assert win.gl is None


def test_closing_the_window_during_an_export_asks_and_the_export_is_logged_when_written(
    qtbot, dataset, monkeypatch, tmp_path, caplog
):
    from dualstage.app.qt import preview_window  # noqa: PLC0415 - the module whose relight is slowed

    from .gui_helpers import dialog  # noqa: PLC0415

    release, started = threading.Event(), threading.Event()

    def slow_relight(*args, **kwargs):
        started.set()
        release.wait(20)
        return relight_dataset(*args, **kwargs)

    win = QtPreviewWindow(dataset)
    win.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
    win.show()
    qtbot.waitUntil(
        lambda: win.gl is not None and win.gl.frames > 0 and win.environment is not None, timeout=20_000
    )
    qtbot.waitUntil(lambda: not win.tasks.busy, timeout=20_000)
    monkeypatch.setattr(preview_window, "relight_dataset", slow_relight)
    still = tmp_path / "relit.png"
    win.save_still(still)
    qtbot.waitUntil(started.is_set, timeout=20_000)
    win.close()
    box = dialog("confirm-dialog")
    assert win.isVisible() and box is not None and str(still) in box.text()
    closing = next(b for b in box.buttons() if b.text() == "Close")
    qtbot.mouseClick(closing, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: not win.isVisible(), timeout=5_000)
    tasks = win.tasks
    with caplog.at_level(logging.INFO, logger="dualstage"):
        release.set()
        tasks._pool.shutdown(wait=True)
    assert still.exists() and any(f"{still} written" in r.getMessage() for r in caplog.records)


def test_the_preview_shows_the_background_sharp_where_the_whole_beam_passed(qtbot, window):
    gl = window.gl
    gl.exact = None  # the GPU preview's own frame, not the exact image
    shown = _scan_pixels(gl)
    rays = window.data.background_rays
    passed = np.all(np.isfinite(rays), axis=-1)
    assert passed.any() and not passed.all()
    # the environment at full resolution along each ray, turned as the view turns it: L(R^T d)
    sharp = window.environment.radiance(rays[passed] @ window.view.rotation) * 2.0**window.view.exposure_ev
    np.testing.assert_allclose(shown[passed], tonemap.to_display_8bit(sharp[None])[0], atol=1)
    # the preview's own view of the background is the fisheye's, blurred: visibly different
    saved, gl._sharp = gl._sharp, None
    blurred = _scan_pixels(gl)
    gl._sharp = saved
    assert np.abs(blurred[passed].astype(int) - shown[passed].astype(int)).max() > 2
    assert np.all(window.data.coverage[~passed] > 0)  # the rest: the object covers some of the beam
