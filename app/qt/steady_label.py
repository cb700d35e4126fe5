"""Labels whose text changes while a scan runs, without re-laying out the window.

A QLabel's size hint follows its text; in a dock, a new hint re-lays out the dock and resizes the plots in
it, which costs more than the redraw (10-20 ms under Xvfb, the largest event-loop stalls we measured).
A steady label takes the width the layout gives it and one line of height, whatever it says.
"""

from __future__ import annotations

from PySide6.QtWidgets import QLabel, QSizePolicy, QWidget


def steady_label(text: str = "", parent: QWidget | None = None) -> QLabel:
    """A one-line label whose size does not depend on its text (the full text is also its tooltip)."""
    label = QLabel(text, parent)
    make_steady(label)
    return label


def make_steady(label: QLabel) -> QLabel:
    label.setWordWrap(False)
    label.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Fixed)
    label.setMinimumHeight(label.fontMetrics().height() + 2)
    return label
