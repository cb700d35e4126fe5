"""The scan monitors over an HDR bracket taken pass by pass, and over a resumed scan: the pass named is the
newest frame's, and scan pixels written in an earlier session show as done (real widgets)."""

import numpy as np
import pytest

from dualstage.app.qt.bounce_monitor import QtBounceMonitor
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
