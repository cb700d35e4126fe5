"""Starting the desktop application: the QApplication, the settings file, the main window (or, for
``dualstage gui --relight DATASET``, the relighting window alone)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pyqtgraph as pg
from PySide6.QtCore import QSettings, QStandardPaths
from PySide6.QtWidgets import QApplication, QMainWindow

from .main_window import QtMainWindow
from .preview_window import QtPreviewWindow

#: Environment variable naming the settings file (tests and several rigs on one account use their own).
SETTINGS_ENV = "DUALSTAGE_SETTINGS"


def settings_path() -> Path:
    """Where the window layout and the operator's choices persist (an INI file)."""
    override = os.environ.get(SETTINGS_ENV)
    if override:
        return Path(override)
    folder = QStandardPaths.writableLocation(QStandardPaths.StandardLocation.GenericConfigLocation)
    return Path(folder or Path.home() / ".config") / "dualstage" / "dualstage.ini"


def application() -> QApplication:
    """The process's QApplication (made once)."""
    app = QApplication.instance()
    if app is None:
        app = QApplication(sys.argv[:1])
    app.setApplicationName("dualstage")
    app.setOrganizationName("dualstage")
    pg.setConfigOptions(imageAxisOrder="row-major")
    return app  # type: ignore[return-value]


def main_window(settings_file: Path | None = None) -> QtMainWindow:
    """A new main window whose settings live in ``settings_file`` (default: ``settings_path()``)."""
    application()
    settings = QSettings(str(settings_file or settings_path()), QSettings.Format.IniFormat)
    return QtMainWindow(settings)


def first_window(settings_file: Path | None = None, *, relight: Path | None = None) -> QMainWindow:
    """The window the application opens with, shown: the relighting window alone on ``relight`` (no
    instrument is needed to relight a dataset), else the main window."""
    window: QMainWindow
    if relight is not None:
        application()
        window = QtPreviewWindow(relight)
    else:
        window = main_window(settings_file)
    window.show()
    return window


def run(settings_file: Path | None = None, *, relight: Path | None = None) -> int:
    """Open ``first_window`` and run until it closes; returns the exit status."""
    app = application()
    window = first_window(settings_file, relight=relight)
    status = int(app.exec())
    del window
    return status
