"""The resume dialog: the scan folder's datasets, each marked complete or incomplete, and what the chosen
one holds (``models/resume_choice.py``); Resume is offered only for an incomplete one."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QColor
from PySide6.QtWidgets import (
    QDialog,
    QDialogButtonBox,
    QFileDialog,
    QHBoxLayout,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QPushButton,
    QVBoxLayout,
    QWidget,
)

from ..models.resume_choice import ListedDataset, ResumeSummary, resume_summary, scan_folder_datasets
from .tasks import QtTaskQueue

COMPLETE_GREY = QColor(140, 140, 140)
PICK_ONE = "Choose a dataset to see what it holds."


class QtResumeDialog(QDialog):
    """Lists the datasets in ``folder``; ``chosen`` carries the dataset to resume once Resume is pressed.

    Reading the datasets goes through ``tasks`` (the disk queue; None: in the GUI thread, for tests).
    """

    chosen = Signal(object)  # Path

    def __init__(self, folder: Path, tasks: QtTaskQueue | None = None, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("resume-dialog")
        self.setWindowTitle("Resume an interrupted scan")
        self.tasks = tasks
        self.folder = folder
        self.folder_label = QLabel()
        self.folder_label.setWordWrap(True)
        other = QPushButton("Other folder\u2026")
        other.clicked.connect(self._choose_folder)
        self.datasets = QListWidget()
        self.datasets.setMinimumSize(420, 160)
        self.summary_label = QLabel(PICK_ONE)
        self.summary_label.setWordWrap(True)
        self.summary_label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.summary_label.setMinimumHeight(6 * self.summary_label.fontMetrics().lineSpacing())
        self.summary_label.setAlignment(Qt.AlignmentFlag.AlignTop | Qt.AlignmentFlag.AlignLeft)
        buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Cancel)
        self.resume_button = buttons.addButton("Resume scan", QDialogButtonBox.ButtonRole.AcceptRole)
        self.resume_button.setEnabled(False)
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        top = QHBoxLayout()
        top.addWidget(self.folder_label, 1)
        top.addWidget(other)
        layout = QVBoxLayout(self)
        layout.addLayout(top)
        layout.addWidget(self.datasets, 1)
        layout.addWidget(self.summary_label)
        layout.addWidget(buttons)
        self.summary: ResumeSummary | None = None
        self.datasets.currentItemChanged.connect(self._selected)
        self.set_folder(folder)

    def set_folder(self, folder: Path, *, select: Path | None = None) -> None:
        """List the datasets in ``folder``; select ``select`` (else the newest incomplete one)."""
        self.folder = folder
        self.folder_label.setText(f"datasets in {folder}:")
        self.folder_label.setToolTip(str(folder))
        self.datasets.clear()
        self._run(
            lambda: scan_folder_datasets(folder), lambda listed: self._show_list(folder, listed, select)
        )

    def selected_path(self) -> Path | None:
        item = self.datasets.currentItem()
        return None if item is None else Path(item.data(Qt.ItemDataRole.UserRole))

    def accept(self) -> None:
        if self.summary is None or not self.summary.can_resume:
            return
        self.chosen.emit(self.summary.path)
        super().accept()

    # --- reading ----------------------------------------------------------------------------------
    def _run(self, work: Callable[[], Any], done: Callable[[Any], None]) -> None:
        if self.tasks is None:
            try:
                result = work()
            except (OSError, ValueError) as exc:
                self._failed(exc)
                return
            done(result)
        else:
            self.tasks.submit(work, done, self._failed)

    def _failed(self, exc: BaseException) -> None:
        self.summary = None
        self.resume_button.setEnabled(False)
        self.summary_label.setText(f"cannot read it: {exc}")

    def _show_list(self, folder: Path, listed: list[ListedDataset], select: Path | None) -> None:
        if folder != self.folder:
            return  # another folder was chosen meanwhile
        self.datasets.clear()
        current = None
        for entry in listed:
            item = QListWidgetItem(entry.describe())
            item.setData(Qt.ItemDataRole.UserRole, str(entry.path))
            item.setToolTip(str(entry.path))
            if entry.complete:
                item.setForeground(COMPLETE_GREY)
            self.datasets.addItem(item)
            if entry.path == select or (select is None and not entry.complete):
                current = item
        if not listed:
            self.summary_label.setText(f"no dataset in {folder}: choose another folder")
        elif current is not None:
            self.datasets.setCurrentItem(current)
        else:
            self.summary_label.setText(f"every dataset here is complete. {PICK_ONE}")

    def _selected(self) -> None:
        path = self.selected_path()
        self.summary = None
        self.resume_button.setEnabled(False)
        if path is None:
            return
        self.summary_label.setText(f"reading {path.name}\u2026")
        self._run(lambda: resume_summary(path), self._show_summary)

    def _show_summary(self, summary: ResumeSummary) -> None:
        if summary.path != self.selected_path():
            return  # the operator chose another meanwhile
        self.summary = summary
        self.summary_label.setText(summary.text)
        self.resume_button.setEnabled(summary.can_resume)
        self.resume_button.setToolTip(
            "Scan what is missing into this dataset" if summary.can_resume else "It is complete"
        )

    def _choose_folder(self) -> None:
        chosen = QFileDialog.getExistingDirectory(self, "Folder of datasets, or a dataset", str(self.folder))
        if not chosen:
            return
        path = Path(chosen)
        if (path / "zarr.json").is_file():  # a dataset itself: list its folder with it selected
            self.set_folder(path.parent, select=path)
        else:
            self.set_folder(path)
