"""The task queue: work still running when its owner (a window) is deleted ends silently."""

from __future__ import annotations

import logging
import threading

import pytest
import shiboken6
from PySide6.QtCore import QObject
from PySide6.QtWidgets import QApplication

from dualstage.app.qt.application import application
from dualstage.app.qt.tasks import QtTaskQueue

pytestmark = pytest.mark.gui


def test_work_finishing_after_its_owner_is_deleted_is_silent(qtbot, caplog):
    application()
    owner = QObject()
    queue = QtTaskQueue("slow", owner)
    release = threading.Event()
    delivered = []
    future = queue.submit(lambda: release.wait(5), delivered.append, delivered.append)
    assert future is not None
    shiboken6.delete(owner)  # the window closes (WA_DeleteOnClose) while the relight runs
    assert not shiboken6.isValid(queue)
    with caplog.at_level(logging.DEBUG):
        release.set()
        future.result(timeout=5)
        qtbot.wait(50)
        QApplication.processEvents()
    assert delivered == []
    assert [r for r in caplog.records if r.levelno >= logging.WARNING] == []


def test_results_come_back_in_the_gui_thread(qtbot):
    application()
    queue = QtTaskQueue("work")
    got = []
    queue.submit(lambda: threading.current_thread().name, got.append)
    qtbot.waitUntil(lambda: got != [], timeout=5_000)
    assert got[0].startswith("work")
    assert not queue.busy
    queue.shutdown()
