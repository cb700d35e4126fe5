"""The log panel: each line in its level's colour, whatever came before it."""

from __future__ import annotations

import logging

import pytest
from PySide6.QtGui import QColor, QTextCursor, QTextFormat

from dualstage.app.qt.application import application
from dualstage.app.qt.log_panel import QtLogPanel

pytestmark = pytest.mark.gui


def _line_colours(panel):
    """(text, foreground colour name or None) of every line shown."""
    out = []
    block = panel.text.document().begin()
    while block.isValid():
        colours = set()
        it = block.begin()
        while not it.atEnd():
            fmt = it.fragment().charFormat()
            brush = fmt.foreground()
            has = fmt.hasProperty(QTextFormat.Property.ForegroundBrush)
            colours.add(brush.color().name() if has else None)
            it += 1
        (colour,) = colours or {None}
        out.append((block.text(), colour))
        block = block.next()
    return out


@pytest.fixture
def panel(qtbot):
    application()
    widget = QtLogPanel()
    qtbot.addWidget(widget)
    widget.resize(600, 300)
    widget.show()
    qtbot.waitExposed(widget)
    yield widget
    widget.detach()


def test_an_info_line_after_an_error_has_the_default_colour(qtbot, panel):
    log = logging.getLogger("dualstage.test")
    log.info("first")
    log.error("the galvo did not answer")
    panel.text.moveCursor(QTextCursor.MoveOperation.End)  # the panel's own cursor now sits in the red line
    log.info("after the error")
    log.warning("careful")
    log.info("and after the warning")
    qtbot.waitUntil(lambda: panel.text.document().blockCount() == 5)
    lines = _line_colours(panel)
    assert [text.split(" ", 1)[1] for text, _ in lines] == [
        "INFO first",
        "ERROR the galvo did not answer",
        "INFO after the error",
        "WARNING careful",
        "INFO and after the warning",
    ]
    assert [colour for _, colour in lines] == [None, QColor("#c62828").name(), None, "#b26a00", None]


def test_the_newest_line_stays_in_view_and_old_lines_scroll_away(qtbot, panel):
    panel.resize(400, 200)
    panel.text.setMaximumBlockCount(50)
    log = logging.getLogger("dualstage.test")
    for i in range(100):
        log.log(logging.ERROR if i % 7 == 0 else logging.INFO, "line %d", i)
    bar = panel.text.verticalScrollBar()
    assert bar.maximum() > 0
    assert bar.value() == bar.maximum()
    assert panel.text.document().blockCount() == 50
    assert panel.text.document().lastBlock().text().endswith("line 99")


def test_lines_below_the_chosen_level_are_not_shown(qtbot, panel):
    panel.level_combo.setCurrentText("warning")
    log = logging.getLogger("dualstage.test")
    log.info("hidden")
    log.warning("shown")
    qtbot.waitUntil(lambda: "shown" in panel.text.toPlainText())
    assert "hidden" not in panel.text.toPlainText()
