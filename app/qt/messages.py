"""Dialogs that say what failed and what the operator can do, and the confirmations before losing anything.

Error boxes are opened window-modal with ``open()`` (not ``exec()``): the event loop keeps running, so
monitors and the scan's progress keep updating behind them.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from PySide6.QtWidgets import QMessageBox, QWidget

from dualstage.instrument.errors import DeviceError

log = logging.getLogger(__name__)


def advice(exc: BaseException) -> str:
    """What the operator can do about ``exc``, in one sentence."""
    if isinstance(exc, DeviceError):
        return (
            "Check that the device is powered and its cable is connected, then connect again "
            "(the instrument panel). A paused scan resumes with Resume."
        )
    if isinstance(exc, OSError):
        return "Check the path, its permissions and the free disk space, then try again."
    if isinstance(exc, ValueError | LookupError):
        return "Correct the named file, field or plugin and try again."
    return "See the log panel for details; the scan's finished blocks are kept on disk."


def show_error(parent: QWidget, what: str, exc: BaseException | str, todo: str | None = None) -> QMessageBox:
    """A non-blocking error box: ``what`` failed, the reason, and what to do; also logged."""
    reason = exc if isinstance(exc, str) else (str(exc) or type(exc).__name__)
    todo = todo or (advice(exc) if isinstance(exc, BaseException) else "")
    log.error("%s: %s", what, reason)
    box = QMessageBox(QMessageBox.Icon.Warning, "dualstage", f"{what}", QMessageBox.StandardButton.Ok, parent)
    box.setObjectName("error-dialog")
    box.setInformativeText(f"{reason}\n\n{todo}".strip())
    box.open()
    return box


def confirm(
    parent: QWidget, title: str, text: str, detail: str, *, yes: str, on_yes: Callable[[], None]
) -> QMessageBox:
    """A non-blocking question; ``on_yes()`` runs when the operator presses ``yes`` (Cancel is the default,
    so Enter or Esc never loses anything)."""
    box = QMessageBox(QMessageBox.Icon.Question, title, text, QMessageBox.StandardButton.Cancel, parent)
    box.setObjectName("confirm-dialog")
    box.setInformativeText(detail)
    button = box.addButton(yes, QMessageBox.ButtonRole.DestructiveRole)
    box.setDefaultButton(QMessageBox.StandardButton.Cancel)
    box.setEscapeButton(QMessageBox.StandardButton.Cancel)
    box.buttonClicked.connect(lambda clicked: on_yes() if clicked is button else None)
    box.open()
    return box
