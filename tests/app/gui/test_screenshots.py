"""The screenshot script documented in docs/desktop-application.md writes what it says."""

from __future__ import annotations

import subprocess
import sys

import pytest
from PySide6.QtGui import QImage

pytestmark = pytest.mark.gui


def test_the_screenshot_script_saves_the_main_window_half_way_through_a_scan(tmp_path):
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "dualstage.app.qt.screenshots",
            "--out",
            str(tmp_path),
            "--grid",
            "6",
            "--only-main",
            "--width",
            "900",
        ],
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    image = QImage(str(tmp_path / "main-window.png"))
    assert image.width() == 900 and image.height() > 400
    # not a blank grab: the window has text, plots and the fisheye frame in it
    colours = {image.pixel(x, y) for x in range(0, 900, 7) for y in range(0, image.height(), 7)}
    assert len(colours) > 50
