"""Steps the desktop-application tests take as an operator would (a helper module, not a test)."""

from __future__ import annotations

from PySide6.QtCore import QElapsedTimer, Qt, QTimer
from PySide6.QtWidgets import QApplication, QMessageBox

from dualstage.instrument.scan_plan import plan_from_dict

#: A scan of 48 frames (4 x 6 points, 2 exposures) in blocks of 2 x 3: a second or two on the virtual stage.
SMALL_PLAN = {"rows": 4, "cols": 6, "exposures": [5e-4, 4e-3], "block": [2, 3], "dark_frames": 1}


def connect(qtbot, window, **options):
    """Connect the virtual stage with ``options`` through the instrument panel, as an operator does."""
    for key, value in options.items():
        window.instrument_panel.chooser.set_option("virtual-stage", key, value)
    qtbot.mouseClick(window.instrument_panel.connect_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: window.instrument_panel.connected is not None, timeout=20_000)
    qtbot.waitUntil(lambda: window.calibration is not None, timeout=5_000)
    return window.instrument_panel.connected


def set_plan(window, out, **fields):
    window.editor.set_plan(plan_from_dict({**SMALL_PLAN, **fields}))
    window.scan_panel.out_edit.setText(str(out))
    assert window.editor.is_valid(), window.editor.problems()


def wait_finished(qtbot, window, timeout=60_000):
    qtbot.waitUntil(lambda: window.session is not None and window.finished_event is not None, timeout=timeout)
    qtbot.waitUntil(lambda: not window.session.latest.pending, timeout=5_000)  # the last frame is shown
    window.monitors.redraw(final=True)


def dialog(name):
    """The newest visible message box named ``name`` ("error-dialog", "confirm-dialog"), or None."""
    boxes = [w for w in QApplication.topLevelWidgets() if isinstance(w, QMessageBox) and w.isVisible()]
    boxes = [b for b in boxes if b.objectName() == name]
    return boxes[-1] if boxes else None


class StallMeter:
    """The longest gap between ticks of a 5 ms timer: how long the event loop was kept from running."""

    def __init__(self) -> None:
        self.clock = QElapsedTimer()
        self.timer = QTimer(interval=5, timeout=self._tick)
        self.timer.setTimerType(Qt.TimerType.PreciseTimer)
        self.gaps: list[float] = []
        self._last: float | None = None

    def start(self) -> None:
        self.clock.start()
        self.timer.start()

    def _tick(self) -> None:
        now = self.clock.nsecsElapsed() / 1e6
        if self._last is not None:
            self.gaps.append(now - self._last)
        self._last = now

    def stop(self) -> float:
        self.timer.stop()
        return max(self.gaps)
