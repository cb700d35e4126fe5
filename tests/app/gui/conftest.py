"""Fixtures of the desktop-application tests: a real main window under Xvfb, with its own settings file.

Every window is closed at the end of its test: a running scan is aborted first and its thread joined, and
the device and disk queues are shut down, so no thread or timer outlives the test.
"""

from __future__ import annotations

import pytest
from PySide6.QtCore import QSettings

from dualstage.app.qt.application import application
from dualstage.app.qt.main_window import QtMainWindow


@pytest.fixture
def make_window(qtbot, tmp_path):
    """``make_window(settings_name="settings.ini", registry=None)`` -> a shown ``QtMainWindow``."""
    application()
    windows = []

    def make(settings_name="settings.ini", registry=None):
        settings = QSettings(str(tmp_path / settings_name), QSettings.Format.IniFormat)
        window = QtMainWindow(settings, registry)
        qtbot.addWidget(window)
        window.show()
        qtbot.waitExposed(window)
        window.activateWindow()  # shortcuts (F5, F6, Shift+F5) go to the active window
        qtbot.waitActive(window)
        windows.append(window)
        return window

    yield make
    for window in windows:
        session = window.session
        if session is not None and session.runner.alive:
            session.abort()
            session.runner.wait(30)
        if window.isVisible():
            window.close()
        window.device_tasks.shutdown(wait=True)
        window.disk_tasks.shutdown(wait=True)
        window.log_panel.detach()


@pytest.fixture
def window(make_window):
    return make_window()
