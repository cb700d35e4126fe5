"""The scan monitors over an HDR bracket taken pass by pass, and over a resumed scan: the pass named is the
newest frame's, scan pixels written in an earlier session show as done, and the fisheye's levels follow
each pass's exposure (real widgets)."""

import numpy as np
import pytest

from dualstage.app.qt.bounce_monitor import QtBounceMonitor
from dualstage.app.qt.fisheye_monitor import QtFisheyeMonitor
from dualstage.app.qt.progress_image import EARLIER_RGB, EARLIER_TEXT, UNSCANNED_RGB, QtProgressImage

pytestmark = pytest.mark.gui


def test_a_scan_resumed_in_its_second_pass_is_labelled_pass_2(qtbot):
    widget = QtBounceMonitor()
    qtbot.addWidget(widget)
    n = 12  # this session's frames: all of the second exposure (the first pass was finished before)
    widget.update_series(
        frame=np.arange(n),
        l_avg=np.ones((n, 3)),
        saturated=np.zeros(n),
        fps=np.ones(n),
        dropped=np.zeros(n),
        rho=0.3,
        exposure=np.full(n, 5e-4),
        exposure_index=np.ones(n, dtype=np.int64),
        passes=3,
    )
    assert widget.exposure_label.text() == "newest frame: exposure 500 µs, pass 2 of 3"
    assert widget._pass_lines == []  # no pass began in this session


def test_scan_pixels_done_in_an_earlier_session_are_not_grey(qtbot):
    widget = QtProgressImage()
    qtbot.addWidget(widget)
    values = np.full((2, 3), np.nan)
    values[1, 2] = 5.0
    earlier = np.zeros((2, 3), dtype=bool)
    earlier[0] = True
    widget.update_image(values, title="t", earlier=earlier)
    rgb = widget.image_item.image
    assert (rgb[0] == EARLIER_RGB).all()
    assert tuple(rgb[1, 0]) == UNSCANNED_RGB
    assert tuple(rgb[1, 2]) != UNSCANNED_RGB
    assert tuple(EARLIER_RGB) != UNSCANNED_RGB and len(set(EARLIER_RGB)) > 1  # a colour, not a grey
    assert EARLIER_TEXT.startswith("done in an earlier session")


def test_fisheye_levels_follow_the_exposure_of_each_pass(qtbot):
    monitor = QtFisheyeMonitor()
    qtbot.addWidget(monitor)
    monitor.scale_combo.setCurrentText("linear")
    rng = np.random.default_rng(1)
    scene = rng.uniform(0.0, 1.0, (32, 32, 3))  # one scene, DN per ms of exposure
    frames = {t: (64 + scene * 400.0 * t * 1e3).astype(np.uint16) for t in (5e-4, 4e-3)}

    def show(t):
        monitor.show_frame(frames[t], exposure_s=t, black_dn=64.0, saturation_dn=4064.0)
        return tuple(float(v) for v in monitor.image_item.getLevels())

    short = show(5e-4)
    assert short[1] == pytest.approx(float(np.max(frames[5e-4][::3, ::3])) - 64.0)
    long = show(4e-3)  # the next pass, eight times the exposure: its own auto levels, not clipped
    assert long[1] == pytest.approx(float(np.max(frames[4e-3][::3, ::3])) - 64.0)
    monitor.histogram.setLevels(5.0, 900.0)  # the operator's levels for the long exposure
    assert show(5e-4) == pytest.approx(short)  # back to the short pass: its levels
    assert show(4e-3) == pytest.approx((5.0, 900.0))  # and the operator's for the long one
