"""Entry boxes with units and ranges an operator can see: a time in s/ms/µs/ns, a galvo command.

``QtSecondsBox`` holds seconds and shows them with a prefix picked by magnitude (``units.format_seconds``:
``200 µs``, never ``0.0002 ms``); it reads what ``plan_text.parse_seconds`` reads (``200u``, ``0.2 ms``,
``2e-4``); its arrows double and halve the time. ``QtCommandBox`` takes any whole number the operator types
(a spin box capped at the range drops the digit that leaves it: 40000 became 4000) and says, in red, when
the number is outside the range the device takes.
"""

from __future__ import annotations

from PySide6.QtCore import Signal
from PySide6.QtGui import QValidator
from PySide6.QtWidgets import QDoubleSpinBox, QSpinBox, QWidget

from dualstage.instrument.units import format_seconds

from ..models.plan_text import parse_seconds

SHOWN_DIGITS = 4  # significant digits of a time in its box
INVALID_STYLE = "color: #c62828;"
TYPED_LIMIT = 999_999  # what a command box lets the operator type, far beyond any device's range


class QtSecondsBox(QDoubleSpinBox):
    """A time in seconds between ``minimum`` and ``maximum`` (s); see the module docstring."""

    def __init__(self, minimum: float, maximum: float, value: float, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setDecimals(12)  # the box rounds its value to this many decimals of a second: 1 ps
        self.setRange(minimum, maximum)
        self.setValue(value)

    def textFromValue(self, value: float) -> str:
        return format_seconds(value, digits=SHOWN_DIGITS)

    def valueFromText(self, text: str) -> float:
        try:
            return parse_seconds(text)
        except ValueError:
            return self.value()

    def validate(self, text: str, pos: int) -> tuple[QValidator.State, str, int]:
        try:
            seconds = parse_seconds(text)
        except ValueError:
            return QValidator.State.Intermediate, text, pos  # typing on: "2", "2e", "2e-"
        if self.minimum() <= seconds <= self.maximum():
            return QValidator.State.Acceptable, text, pos
        return QValidator.State.Intermediate, text, pos

    def stepBy(self, steps: int) -> None:
        self.setValue(self.value() * 2.0**steps)


class QtCommandBox(QSpinBox):
    """A galvo command (whole units) on ``axis``, allowed in ``[low, high]``; ``problem_changed`` carries
    ``problem()`` whenever it changes."""

    problem_changed = Signal(str)

    def __init__(self, axis: str, low: int, high: int, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.axis = axis
        self.setRange(-TYPED_LIMIT, TYPED_LIMIT)
        self._problem = ""
        self.low, self.high = low, high
        self.valueChanged.connect(self.check)

    def set_allowed(self, low: int, high: int) -> None:
        """The range the device takes (its soft limits), inclusive, in command units."""
        self.low, self.high = low, high
        self.check()

    def allowed(self) -> bool:
        return self.low <= self.value() <= self.high

    def problem(self) -> str:
        """Why the present value cannot be sent ("" when it can)."""
        return self._problem

    def check(self) -> None:
        """Say whether the value is allowed (also after a ``setValue`` with the signals blocked)."""
        value = self.value()
        problem = (
            ""
            if self.allowed()
            else (
                f"galvo {self.axis} {value} is outside the galvo's range {self.low} to {self.high}: not sent"
            )
        )
        if problem != self._problem:
            self._problem = problem
            self.setStyleSheet(INVALID_STYLE if problem else "")
            self.problem_changed.emit(problem)
