"""A one-line label that shortens its text in the middle to the width it has (status-bar paths).

A dataset's path is long and its end (the dataset's name) and start (what happens) both matter: the label
keeps both and drops the middle with an ellipsis; the whole text is its tooltip. It asks for the width of
the whole text and takes less when the bar has less (down to its minimum width).
"""

from __future__ import annotations

from PySide6.QtCore import QSize, Qt
from PySide6.QtGui import QResizeEvent
from PySide6.QtWidgets import QLabel, QSizePolicy, QWidget


class QtElidedLabel(QLabel):
    """``setText`` takes the whole text; ``text()`` returns it, ``shown_text()`` what fits the width."""

    def __init__(self, text: str = "", parent: QWidget | None = None, *, minimum_width: int = 80) -> None:
        super().__init__(parent)
        self._full = ""
        self.setWordWrap(False)
        self.setSizePolicy(QSizePolicy.Policy.Preferred, QSizePolicy.Policy.Fixed)
        self.setMinimumWidth(minimum_width)
        self.setMinimumHeight(self.fontMetrics().height() + 2)
        self.setText(text)

    def setText(self, text: str) -> None:
        self._full = text
        self.setToolTip(text)
        self._elide()
        self.updateGeometry()

    def sizeHint(self) -> QSize:
        """The whole text's width (the label asks for it; the layout may give less)."""
        margins = self.contentsMargins()
        width = self.fontMetrics().horizontalAdvance(self._full) + margins.left() + margins.right() + 4
        return QSize(max(width, self.minimumWidth()), self.minimumHeight())

    def minimumSizeHint(self) -> QSize:
        return QSize(self.minimumWidth(), self.minimumHeight())

    def text(self) -> str:
        """The whole text (what ``setText`` was given)."""
        return self._full

    def shown_text(self) -> str:
        """What the label shows: the text, shortened in the middle to the label's width."""
        return super().text()

    def resizeEvent(self, event: QResizeEvent) -> None:
        super().resizeEvent(event)
        self._elide()

    def _elide(self) -> None:
        width = max(0, self.contentsRect().width())
        super().setText(self.fontMetrics().elidedText(self._full, Qt.TextElideMode.ElideMiddle, width))
