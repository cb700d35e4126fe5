"""The log panel: dualstage's log records, from any thread, in the GUI (newest at the bottom).

Each line is written with its own character format (errors red, warnings amber, the rest the default), never
the format of the text before it or of where the panel's cursor happens to sit.
"""

from __future__ import annotations

import logging
import time

from PySide6.QtCore import QObject, Signal
from PySide6.QtGui import QBrush, QColor, QFontDatabase, QTextBlockFormat, QTextCharFormat, QTextCursor
from PySide6.QtWidgets import QComboBox, QHBoxLayout, QLabel, QPlainTextEdit, QVBoxLayout, QWidget

MAX_LINES = 5000  # older lines scroll away: hours of scanning must not grow the widget without bound
LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}
ERROR_COLOUR = "#c62828"
WARNING_COLOUR = "#b26a00"


def line_format(level: int) -> QTextCharFormat:
    """The character format of a line of ``level``: a colour for errors and warnings, else the default."""
    fmt = QTextCharFormat()
    if level >= logging.ERROR:
        fmt.setForeground(QBrush(QColor(ERROR_COLOUR)))
    elif level >= logging.WARNING:
        fmt.setForeground(QBrush(QColor(WARNING_COLOUR)))
    return fmt


class _Bridge(QObject):
    record = Signal(int, str)


class QtLogHandler(logging.Handler):
    """A logging handler whose records reach the GUI thread as a queued signal."""

    def __init__(self) -> None:
        super().__init__()
        self.bridge = _Bridge()
        self.setFormatter(logging.Formatter("%(levelname)s %(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        try:
            stamp = time.strftime("%H:%M:%S", time.localtime(record.created))
            self.bridge.record.emit(record.levelno, f"{stamp} {self.format(record)}")
        except RuntimeError:  # the panel is gone (the window closed while a thread still logs)
            pass


class QtLogPanel(QWidget):
    """Shows records of level ``level`` and above from the ``dualstage`` loggers."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.text = QPlainTextEdit()
        self.text.setReadOnly(True)
        self.text.setMaximumBlockCount(MAX_LINES)
        self.text.setFont(QFontDatabase.systemFont(QFontDatabase.SystemFont.FixedFont))
        self.level_combo = QComboBox()
        self.level_combo.addItems(list(LEVELS))
        self.level_combo.setCurrentText("info")
        row = QHBoxLayout()
        row.addWidget(QLabel("show"))
        row.addWidget(self.level_combo)
        row.addStretch()
        layout = QVBoxLayout(self)
        layout.setContentsMargins(2, 2, 2, 2)
        layout.addLayout(row)
        layout.addWidget(self.text)
        self.handler = QtLogHandler()
        self.handler.bridge.record.connect(self._append)
        self.logger = logging.getLogger("dualstage")
        self.logger.addHandler(self.handler)
        if self.logger.level == logging.NOTSET or self.logger.level > logging.INFO:
            self.logger.setLevel(logging.INFO)

    def _append(self, level: int, line: str) -> None:
        if level < LEVELS[self.level_combo.currentText()]:
            return
        bar = self.text.verticalScrollBar()
        follow = bar.value() == bar.maximum()  # the newest line stays in view unless the operator scrolled up
        document = self.text.document()
        fmt = line_format(level)
        cursor = QTextCursor(document)  # its own cursor: the panel's (a click, a selection) is left alone
        cursor.movePosition(QTextCursor.MoveOperation.End)
        cursor.beginEditBlock()
        if not document.isEmpty():
            cursor.insertBlock(QTextBlockFormat(), fmt)
        cursor.insertText(line, fmt)
        cursor.endEditBlock()
        if follow:
            bar.setValue(bar.maximum())

    def detach(self) -> None:
        """Stop receiving records (the window is closing)."""
        self.logger.removeHandler(self.handler)
