"""The Process dialog: a dataset's raw frames to its reflectance field, from the window.

It says what the dataset is (``DatasetReadiness``), lets the operator choose where to run (threads on
this computer, or a Dask cluster's scheduler address, whose workers see the dataset at the same path),
and shows the blocks done, the time left and Cancel while ``ProcessingJob`` works in its thread; a
timer reads the job's status every 100 ms, so the window never waits on it. A cancelled processing keeps
its blocks: Continue processes the others. When it is done, Relight opens the relight window on the
result (``on_processed`` is called with the dataset after each processing that finished).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from html import escape
from pathlib import Path

from PySide6.QtCore import Qt, QTimer
from PySide6.QtGui import QCloseEvent
from PySide6.QtWidgets import (
    QButtonGroup,
    QDialog,
    QGridLayout,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QProgressBar,
    QPushButton,
    QRadioButton,
    QVBoxLayout,
    QWidget,
)

from dualstage.instrument.field_graph import full_scheduler_address, scheduler_address_problem

from ..models.processing_job import DatasetReadiness, JobState, ProcessingJob
from .steady_label import steady_label

log = logging.getLogger(__name__)

POLL_MS = 100


class QtProcessDialog(QDialog):
    """See the module docstring; ``relight(dataset)`` opens the relight window."""

    def __init__(
        self,
        dataset: Path,
        *,
        relight: Callable[[Path], object],
        on_processed: Callable[[Path], None] | None = None,
        job: ProcessingJob | None = None,
        parent: QWidget | None = None,
    ) -> None:
        super().__init__(parent)
        self.setObjectName("process-dialog")
        self.setWindowTitle(f"Process {dataset.name}")
        self.dataset, self.relight, self.on_processed = dataset, relight, on_processed
        self.job = job or ProcessingJob(dataset)
        self.readiness = DatasetReadiness.read(dataset)
        self._last_state = JobState.READY
        self.path_label = QLabel(f"<b>{escape(str(dataset))}</b>")
        self.path_label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.about_label = QLabel(escape(self.readiness.text()))
        self.about_label.setWordWrap(True)
        self.threads = QRadioButton("Threads on this computer")
        self.cluster = QRadioButton("A Dask cluster, scheduler at:")
        self.threads.setChecked(True)
        group = QButtonGroup(self)
        group.addButton(self.threads)
        group.addButton(self.cluster)
        self.address = QLineEdit()
        self.address.setPlaceholderText("tcp://host:8786 (its workers must see the dataset at this path)")
        self.address.setEnabled(False)
        self.cluster.toggled.connect(self.address.setEnabled)
        self.address.textChanged.connect(lambda _text: self._update())
        self.cluster.toggled.connect(lambda _on: self._update())
        self.progress = QProgressBar()
        self.progress.setFormat("%v of %m blocks")
        self.status_label = steady_label()
        self.status_label.setWordWrap(True)
        self.process_button = QPushButton("Process")
        self.process_button.setObjectName("process-button")
        self.process_button.clicked.connect(self.start)
        self.cancel_button = QPushButton("Cancel processing")
        self.cancel_button.clicked.connect(self.cancel_processing)
        self.relight_button = QPushButton("Relight")
        self.relight_button.setObjectName("relight-button")
        self.relight_button.clicked.connect(self._relight)
        self.close_button = QPushButton("Close")
        self.close_button.clicked.connect(self.close)

        where = QGridLayout()
        where.addWidget(QLabel("Run on:"), 0, 0)
        where.addWidget(self.threads, 0, 1, 1, 2)
        where.addWidget(self.cluster, 1, 1)
        where.addWidget(self.address, 1, 2)
        buttons = QHBoxLayout()
        for button in (self.process_button, self.cancel_button, self.relight_button):
            buttons.addWidget(button)
        buttons.addStretch(1)
        buttons.addWidget(self.close_button)
        layout = QVBoxLayout(self)
        layout.addWidget(self.path_label)
        layout.addWidget(self.about_label)
        layout.addLayout(where)
        layout.addWidget(self.progress)
        layout.addWidget(self.status_label)
        layout.addLayout(buttons)
        self.resize(640, 260)
        self.timer = QTimer(self, interval=POLL_MS)
        self.timer.timeout.connect(self._update)
        self._update()

    def scheduler(self) -> str | None:
        """None (threads) or the address typed."""
        return full_scheduler_address(self.address.text()) if self.cluster.isChecked() else None

    def start(self) -> None:
        """Process, or continue a cancelled or stopped processing."""
        if self.readiness.problem or self.job.status().state.active:
            return
        scheduler = self.scheduler()
        log.info("processing %s on %s", self.dataset, scheduler or "threads")
        self.job.start(scheduler)
        self.timer.start()
        self._update()

    def cancel_processing(self) -> None:
        """Stop after the block that runs; the blocks done are kept (Continue processes the others)."""
        self.job.cancel()
        self._update()

    def _update(self) -> None:
        status = self.job.status()
        state = status.state
        if status.total:
            self.progress.setRange(0, status.total)
            self.progress.setValue(status.done)
        elif state.active:
            self.progress.setRange(0, 0)  # busy until the first count
        else:
            self.progress.setRange(0, 1)  # not busy: nothing was counted (a failed start)
            self.progress.setValue(0)
        address_problem = scheduler_address_problem(self.address.text()) if self.cluster.isChecked() else ""
        cluster_ok = address_problem == ""
        if self.readiness.problem:
            self.status_label.setText(escape(self.readiness.problem))
        elif address_problem and not state.active:
            self.status_label.setText(escape(f"Cluster address: {address_problem}."))
        else:
            self.status_label.setText(escape(status.text()))
        self.process_button.setEnabled(not self.readiness.problem and not state.active and cluster_ok)
        self.process_button.setToolTip(address_problem.capitalize())
        stopped = self.readiness.field == "interrupted"  # a stopped run's blocks are there to continue
        self.process_button.setText(
            "Process again" if self.readiness.field == "processed" else "Continue" if stopped else "Process"
        )
        # once every block is stored only the preview cache is left: nothing a cancel would keep
        self.cancel_button.setEnabled(
            state is JobState.RUNNING and (not status.total or status.done < status.total)
        )
        self.relight_button.setEnabled(state is JobState.DONE or self.readiness.field == "processed")
        for widget in (self.threads, self.cluster, self.address):
            widget.setEnabled(not state.active and (widget is not self.address or self.cluster.isChecked()))
        if state is not self._last_state:
            self._ended(state)

    def _ended(self, state: JobState) -> None:
        self._last_state = state
        if state.active:
            return
        self.timer.stop()
        status = self.job.status()
        self.readiness = DatasetReadiness.read(self.dataset)  # a stopped run leaves a field to continue
        self.about_label.setText(escape(self.readiness.text()))
        if state is JobState.DONE:
            log.info("processed %s: %s", self.dataset, status.text())
            if self.on_processed is not None:
                self.on_processed(self.dataset)
        elif state is JobState.CANCELLED:
            log.info("processing %s cancelled after %d of %d blocks", self.dataset, status.done, status.total)
        elif state is JobState.FAILED:
            log.error("processing %s failed: %s", self.dataset, status.error)
        self._update()

    def _relight(self) -> None:
        self.relight(self.dataset)
        self.close()

    def closeEvent(self, event: QCloseEvent) -> None:
        """Closing while it runs cancels (the blocks done are kept)."""
        if self.job.status().state.active:
            self.job.cancel()
            log.info("processing %s: the dialog was closed; stopping after the block that runs", self.dataset)
        self.timer.stop()
        super().closeEvent(event)
