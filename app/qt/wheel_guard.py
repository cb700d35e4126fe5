"""Scrolling a panel must not edit it: spin boxes and combo boxes take the mouse wheel only once focused.

Qt gives the wheel to whatever control is under the pointer, so scrolling the Scan panel with the wheel
changed the plan (a new operator found rows going from 24 to 21). Guarded controls pass an unfocused wheel
on to the scroll area, and take focus only by click or Tab.
"""

from __future__ import annotations

from PySide6.QtCore import QEvent, QObject, Qt
from PySide6.QtWidgets import QAbstractSpinBox, QComboBox, QWidget


class _WheelGuard(QObject):
    def eventFilter(self, watched: QObject, event: QEvent) -> bool:
        if event.type() == QEvent.Type.Wheel and isinstance(watched, QWidget) and not watched.hasFocus():
            event.ignore()  # on to the parent: the scroll area scrolls
            return True
        return False


_GUARD: _WheelGuard | None = None


def guard_wheel(root: QWidget) -> None:
    """Guard every spin box and combo box below ``root``."""
    global _GUARD  # noqa: PLW0603 - one stateless filter serves every control
    if _GUARD is None:
        _GUARD = _WheelGuard()
    for widget in root.findChildren(QAbstractSpinBox) + root.findChildren(QComboBox):
        widget.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
        widget.installEventFilter(_GUARD)
