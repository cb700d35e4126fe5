"""The scan panel: the plan, where the dataset goes, the calibration it uses, the scan's buttons and its
progress. The buttons only ask; the main window decides (it confirms an abort, checks the instrument)."""

from __future__ import annotations

import time
from pathlib import Path

from PySide6.QtCore import Signal
from PySide6.QtWidgets import (
    QFileDialog,
    QFormLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QProgressBar,
    QPushButton,
    QVBoxLayout,
    QWidget,
)

from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.states import RunState

from ..models.scan_status import FrameCounts, ScanProgress
from .plan_editor import QtPlanEditor
from .resume_dialog import QtResumeDialog
from .steady_label import steady_label
from .tasks import QtTaskQueue


def default_dataset_path(parent: Path) -> Path:
    """A new, unused dataset name under ``parent``: ``scan-YYYYmmdd-HHMMSS``."""
    return parent / time.strftime("scan-%Y%m%d-%H%M%S")


class QtScanPanel(QWidget):
    """See the module docstring. The requests are signals the main window acts on."""

    start_requested = Signal()
    pause_requested = Signal()
    resume_requested = Signal()
    abort_requested = Signal()
    resume_dataset_requested = Signal(object)  # Path
    calibration_file_requested = Signal(object)  # Path, or None for the instrument's built-in one

    def __init__(self, parent: QWidget | None = None, *, disk_tasks: QtTaskQueue | None = None) -> None:
        super().__init__(parent)
        self.disk_tasks = disk_tasks  # the resume dialog reads the datasets through it
        self.resume_dialog: QtResumeDialog | None = None
        self.editor = QtPlanEditor()
        self.out_edit = QLineEdit()
        self.out_edit.setPlaceholderText("new dataset directory")
        self.out_edit.setToolTip("The new dataset (a directory); it must not exist yet")
        browse = QPushButton("Browse\u2026")
        browse.clicked.connect(self._browse_out)
        self.calibration_label = QLabel("calibration: none (connect an instrument or load a file)")
        self.calibration_label.setWordWrap(True)
        self.calibration_button = QPushButton("Load calibration\u2026")
        self.calibration_button.clicked.connect(self.ask_calibration_file)
        self.builtin_button = QPushButton("Use built-in")
        self.builtin_button.setToolTip("The instrument plugin's own calibration (the virtual stage's truth)")
        self.builtin_button.clicked.connect(lambda: self.calibration_file_requested.emit(None))

        self.start_button = QPushButton("Start")
        self.pause_button = QPushButton("Pause")
        self.abort_button = QPushButton("Abort")
        self.resume_dataset_button = QPushButton("Resume interrupted scan\u2026")
        self.resume_dataset_button.setToolTip("Finish a dataset whose journal is incomplete")
        self.start_button.clicked.connect(self.start_requested)
        self.pause_button.clicked.connect(self._pause_clicked)
        self.abort_button.clicked.connect(self.abort_requested)
        self.resume_dataset_button.clicked.connect(self.ask_resume_dataset)
        self.scan_progress = ScanProgress()
        self.progress = QProgressBar()
        self.progress.setRange(0, 1)
        self.progress.setValue(0)
        self.progress_label = steady_label("idle")
        self._show_scan_progress()
        self.state_label = steady_label("")

        out_row = QHBoxLayout()
        out_row.addWidget(self.out_edit)
        out_row.addWidget(browse)
        calibration_row = QHBoxLayout()
        calibration_row.addWidget(self.calibration_button)
        calibration_row.addWidget(self.builtin_button)
        target = QGroupBox("Dataset")
        form = QFormLayout(target)
        form.addRow("output", out_row)
        form.addRow(self.calibration_label)
        form.addRow(calibration_row)
        buttons = QHBoxLayout()
        for button in (self.start_button, self.pause_button, self.abort_button):
            buttons.addWidget(button)
        run = QGroupBox("Run")
        run_layout = QVBoxLayout(run)
        run_layout.addLayout(buttons)
        run_layout.addWidget(self.resume_dataset_button)
        run_layout.addWidget(self.progress)
        run_layout.addWidget(self.progress_label)
        run_layout.addWidget(self.state_label)
        plan_box = QGroupBox("Plan")
        plan_layout = QVBoxLayout(plan_box)
        plan_layout.addWidget(self.editor)
        layout = QVBoxLayout(self)
        layout.addWidget(run)
        layout.addWidget(target)
        layout.addWidget(plan_box)
        layout.addStretch()
        self._running = False
        self._instrument_ready = False
        self.out_edit.textChanged.connect(self._out_changed)
        self.editor.plan_changed.connect(lambda _plan: self._update_start())
        self.set_state(None)

    # --- the operator's requests ------------------------------------------------------------------
    def output_path(self) -> Path | None:
        text = self.out_edit.text().strip()
        return Path(text).expanduser() if text else None

    def _out_changed(self) -> None:
        out = self.output_path()
        self.editor.set_target_directory(out.parent if out is not None else None)

    def _start_folder(self) -> str:
        """Where the folder dialogs open: the folder of the output directory, when it exists."""
        out = self.output_path()
        for folder in (out, out.parent) if out is not None else ():
            if folder.is_dir():
                return str(folder)
        return str(Path.home())

    def _browse_out(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Folder for the new dataset", self._start_folder())
        if folder:
            self.out_edit.setText(str(default_dataset_path(Path(folder))))

    def set_output_path(self, path: Path) -> None:
        """Propose ``path`` as the new dataset's directory."""
        self.out_edit.setText(str(path))

    def ask_calibration_file(self) -> None:
        """Ask for a calibration file to make active (File > Load calibration)."""
        name, _ = QFileDialog.getOpenFileName(
            self, "Calibration file", self._start_folder(), "Calibration (*.json *.toml)"
        )
        if name:
            self.calibration_file_requested.emit(Path(name))

    def ask_resume_dataset(self) -> None:
        """Ask for an interrupted dataset to finish (File > Resume interrupted scan): the datasets of the
        scan folder, marked complete or incomplete, with a summary of the chosen one."""
        if self.resume_dialog is not None and self.resume_dialog.isVisible():
            self.resume_dialog.raise_()
            return
        out = self.output_path()
        folder = out.parent if out is not None and out.parent.is_dir() else Path.home()
        dialog = QtResumeDialog(folder, self.disk_tasks, self)
        dialog.chosen.connect(self.resume_dataset_requested.emit)
        dialog.finished.connect(lambda _result: self._resume_dialog_closed(dialog))
        self.resume_dialog = dialog
        dialog.open()

    def _resume_dialog_closed(self, dialog: QtResumeDialog) -> None:
        if self.resume_dialog is dialog:
            self.resume_dialog = None
        dialog.deleteLater()

    def _pause_clicked(self) -> None:
        if self.pause_button.text() == "Resume":
            self.resume_requested.emit()
        else:
            self.pause_requested.emit()

    # --- what the panel shows ---------------------------------------------------------------------
    def set_calibration_text(self, text: str) -> None:
        self.calibration_label.setText(f"calibration: {text}")

    def set_state(self, state: RunState | None, message: str = "") -> None:
        """Enable the buttons that make sense in ``state`` (None: no scan yet)."""
        running = state is not None and state.active
        self._running = running
        self._update_start()
        self.resume_dataset_button.setEnabled(not running)
        self.pause_button.setEnabled(state is not None and state.can_pause)
        self.pause_button.setText("Resume" if state is RunState.PAUSED else "Pause")
        self.abort_button.setEnabled(state is not None and state.can_abort)
        self.editor.set_read_only(running)
        self.out_edit.setReadOnly(running)
        self.calibration_button.setEnabled(not running)
        self.builtin_button.setEnabled(not running)
        if state is not None:
            shown = message if message and message != state.value else ""
            self.state_label.setText(f"{state.value}: {shown}" if shown else state.value)

    def set_instrument_ready(self, ready: bool) -> None:
        """Whether an instrument is connected (Start needs one)."""
        self._instrument_ready = ready
        self._update_start()

    def _update_start(self) -> None:
        """Start only for a plan that can run on a connected instrument: otherwise its button says why."""
        problems = self.editor.problems()
        if not self._instrument_ready:
            why = "Cannot start: no instrument is connected (Instrument tab, Connect)"
        elif problems:
            why = f"Cannot start: {problems[0]}"
        else:
            why = "Start the plan into the output directory (F5)"
        self.start_button.setEnabled(not self._running and self._instrument_ready and self.editor.is_valid())
        self.start_button.setToolTip(why)

    def begin_progress(self, counts: FrameCounts) -> None:
        """A scan starts with ``counts`` already written (a resumed one part-way)."""
        self.scan_progress.begin(counts)
        self._show_scan_progress()

    def show_progress(self, event: RunEvent) -> None:
        """The counts, rate and ETA of ``event`` (``models/scan_status.py``: no ETA once the run ended)."""
        self.scan_progress.update(event)
        self._show_scan_progress()

    def _show_scan_progress(self) -> None:
        progress = self.scan_progress
        self.progress.setMaximum(progress.maximum)
        self.progress.setValue(min(progress.done, progress.maximum))
        self.progress.setFormat(progress.bar_text().replace("%", "%%"))
        self.progress_label.setText(progress.rate_text())
