"""One page of the calibration wizard: a step's instructions, Run/Redo, the live view, then its result.

While the step runs (in the wizard's device queue) the page shows a busy bar and the camera's frames; then
the picture the step fitted with its features circled (large circles for a few features, small ones for a
grid of spots), what it measured, and a plot of its residuals in the step's own unit. Next is enabled once
the step succeeded and no earlier step has run again since (``calibration_wizard_model``).
"""

from __future__ import annotations

import math
from html import escape
from typing import Any, Protocol

import numpy as np
import pyqtgraph as pg
from numpy.typing import NDArray
from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QHBoxLayout,
    QLabel,
    QProgressBar,
    QPushButton,
    QSplitter,
    QVBoxLayout,
    QWidget,
    QWizardPage,
)

from dualstage.instrument.calibration_steps import CalibrationStep, StepResult, Verdict
from dualstage.instrument.units import format_duration

from ..models.calibration_wizard_model import (
    CalibrationWizardModel,
    StepState,
    StepStatus,
    fitted_circle,
    residual_summary,
)
from .fisheye_monitor import NO_FRAME, READOUT_HINT, QtFisheyeMonitor
from .steady_label import steady_label

MAX_LABELS = 40  # feature labels drawn on a result picture; more would hide the picture
FEATURE_PEN = (0, 230, 255)
ERROR_STYLE = "color: #c62828"
VERDICT_COLOURS = {Verdict.PASS: "#2e7d32", Verdict.WARN: "#b26a00", Verdict.FAIL: "#c62828"}
FEW_FEATURES = 20  # up to this many features get large circles; a grid of spots gets small ones
#: The monitor's own hints speak of the main window (connect, the progress image); here they would mislead.
HINTS = {
    NO_FRAME: "no frame yet: press Run step",
    READOUT_HINT: "point at the picture: the value under the cursor",
}


class StepHost(Protocol):
    """What a step page needs of its wizard (``QtCalibrationWizard``): the model, Run, the black level
    and the saturation of its frames."""

    model: CalibrationWizardModel | None
    saturation_dn: float

    def run_step(self, name: str) -> None: ...

    def black_dn(self) -> float: ...


class QtCalibrationStepPage(QWizardPage):
    """One step: its instructions, Run/Redo, the live view then the result, and the residual plot."""

    def __init__(self, wizard: StepHost, step: CalibrationStep, number: int, total: int) -> None:
        super().__init__()
        self.wizard_, self.step = wizard, step
        self.setObjectName(f"calibration-step-{step.name}")
        self.setTitle(f"Step {number} of {total}: {step.title}")
        self.shown_result: StepResult | None = None
        self._first_frame = False
        self.live_shown = 0  # frames of this step's runs shown as they came
        instructions = QLabel(f"<b>Before you press Run:</b> {escape(step.instructions)}")
        instructions.setWordWrap(True)
        self.run_button = QPushButton("Run step")
        self.run_button.clicked.connect(lambda: wizard.run_step(step.name))
        self.progress = QProgressBar()
        self.progress.setRange(0, 0)  # busy: a step does not know how many frames it will take
        self.progress.setMaximumWidth(160)
        self.status_label = steady_label()
        self.error_label = QLabel()
        self.error_label.setWordWrap(True)
        self.error_label.setStyleSheet(ERROR_STYLE)
        self.error_label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.view_label = steady_label()
        self.monitor = QtFisheyeMonitor()
        for box in (self.monitor.masks_box, self.monitor.grid_box):
            box.hide()  # they draw a calibration, and the one being measured is not one yet
        self.monitor.graphics.scene().sigMouseMoved.connect(self._replace_hint)  # after the monitor's own
        self._replace_hint()
        self.features = pg.ScatterPlotItem(
            symbol="o", size=14, pen=pg.mkPen(FEATURE_PEN, width=1.5), brush=None
        )
        self.circle = pg.PlotCurveItem(pen=pg.mkPen(FEATURE_PEN, width=1, style=Qt.PenStyle.DashLine))
        self.labels: list[pg.TextItem] = []
        for item in (self.features, self.circle):
            item.setZValue(20)
            self.monitor.view.addItem(item)
        self.plot = pg.PlotWidget()
        self.plot.setMinimumWidth(320)
        self.plot.getAxis("left").enableAutoSIPrefix(False)  # the unit in the label is the unit of the ticks
        self.plot.setLabel("bottom", "index, in the order the step measured them")
        self.residual_label = QLabel()
        self.residual_label.setWordWrap(True)
        self.plot.addLine(y=0, pen=pg.mkPen((150, 150, 150), style=Qt.PenStyle.DashLine))
        self.residuals = self.plot.plot([], [], pen=None, symbol="o", symbolSize=4, symbolBrush=FEATURE_PEN)
        self.no_residuals = QLabel("no result yet")
        self.no_residuals.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.lines_label = QLabel()
        self.lines_label.setWordWrap(True)
        self.lines_label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)

        run_row = QHBoxLayout()
        run_row.addWidget(self.run_button)
        run_row.addWidget(self.progress)
        run_row.addWidget(self.status_label, 1)
        left = QWidget()
        left_layout = QVBoxLayout(left)
        left_layout.setContentsMargins(0, 0, 0, 0)
        left_layout.addWidget(self.view_label)
        left_layout.addWidget(self.monitor, 1)
        right = QWidget()
        right_layout = QVBoxLayout(right)
        right_layout.setContentsMargins(0, 0, 0, 0)
        right_layout.addWidget(QLabel("<b>Measured</b>"))
        right_layout.addWidget(self.lines_label)
        right_layout.addWidget(QLabel("<b>Residuals of the fit</b>"))
        right_layout.addWidget(self.residual_label)
        right_layout.addWidget(self.plot, 1)
        right_layout.addWidget(self.no_residuals, 1)
        split = QSplitter()
        split.addWidget(left)
        split.addWidget(right)
        split.setSizes([620, 420])
        layout = QVBoxLayout(self)
        layout.addWidget(instructions)
        layout.addLayout(run_row)
        layout.addWidget(self.error_label)
        layout.addWidget(split, 1)
        self.plot.hide()
        self.refresh()

    def isComplete(self) -> bool:  # Next: the step succeeded and is not out of date
        model = self.wizard_.model
        return model is not None and model.state(self.step.name).status is StepStatus.DONE

    def refresh(self) -> None:
        """Show the model's state of this step (buttons, status, error, result)."""
        model = self.wizard_.model
        if model is None:
            return
        state = model.state(self.step.name)
        status = state.status
        why = model.why_not_run(self.step.name)
        self.run_button.setText("Run step" if state.runs == 0 else "Redo step")
        self.run_button.setEnabled(not why)
        self.run_button.setToolTip(why or "Take this step's frames and fit them (again)")
        self.progress.setVisible(status is StepStatus.RUNNING)
        self.status_label.setText(_status_text(state, why))
        error = (
            f"<b>The step failed:</b> {escape(state.error)}<br><b>What to do:</b> {escape(state.todo)}"
            if state.error
            else ""
        )
        self.error_label.setText(error)
        self.error_label.setVisible(bool(error))
        if status is StepStatus.FAILED and state.verdict is not None and state.result is not None:
            if state.result is not self.shown_result:  # it measured, but a figure is out of tolerance
                self.show_result(state.result)
        elif status is StepStatus.FAILED:
            self._show_failure()
        elif (
            state.result is not None
            and state.result is not self.shown_result
            and status is not StepStatus.RUNNING
        ):
            self.show_result(state.result)
        self.lines_label.setEnabled(status is StepStatus.DONE)
        self.completeChanged.emit()

    def begin_run(self) -> None:
        """The step starts: its old features go; the next frame shown resets the levels."""
        self._first_frame = True
        self._clear_features()
        self.plot.hide()
        self.residual_label.setText("")
        self.no_residuals.setText("the residuals come with the result")
        self.no_residuals.show()
        self.view_label.setText("Live: waiting for the camera's first frame\u2026")

    def show_live(
        self,
        image: NDArray[Any],
        exposure_s: float,
        frames: int,
        elapsed_s: float,
        seconds_left: float | None = None,
    ) -> None:
        """A raw camera frame (DN, (H, W, 3)) the running step took, its ``frames``-th; ``seconds_left``:
        about how long the calibration's steps not done yet take."""
        self.live_shown += 1
        self.view_label.setText(f"Live: the camera's frames as the step takes them (frame {frames})")
        self.monitor.show_frame(
            image,
            exposure_s=exposure_s,
            black_dn=self.wizard_.black_dn(),
            saturation_dn=self.wizard_.saturation_dn,
        )
        self._replace_hint()
        if self._first_frame:
            self._first_frame = False
            self.monitor.auto_levels()
        left = (
            f"; about {format_duration(seconds_left)} left in the calibration"
            if seconds_left is not None
            else ""
        )
        self.status_label.setText(f"Running: {frames} frames in {elapsed_s:.1f} s{left}\u2026")

    def _show_failure(self) -> None:
        """A failed run has no result: the view keeps the last frame it took, which often shows why."""
        self.shown_result = None
        self._clear_features()
        self.view_label.setText("The last frame the step took before it failed")
        self.lines_label.setText("nothing: the step failed")
        self.plot.hide()
        self.residual_label.setText("")
        self.no_residuals.setText("no residuals: the step failed")
        self.no_residuals.show()

    def show_result(self, result: StepResult) -> None:
        """The step's picture with its features, its lines and figures, its residual plot."""
        self.shown_result = result
        self._clear_features()
        if result.image is not None:
            self.monitor.show_frame(result.image, exposure_s=0.0, black_dn=0.0, saturation_dn=math.inf)
            self.monitor.auto_levels()
            self.monitor.exposure_label.setText("")
            self._replace_hint()
            circled = ", its features circled" if result.features else ""
            self.view_label.setText(f"Result: the picture the step fitted (black level subtracted){circled}")
        else:
            self.view_label.setText("Result: this step has no picture")
        if result.features:
            rows = [f[0] for f in result.features]
            cols = [f[1] for f in result.features]
            size = 14 if len(rows) <= FEW_FEATURES else 7
            self.features.setData(cols, rows, size=size)  # continuous pixel coordinates: x = col, y = row
            for row, col, text in [f for f in result.features if f[2]][:MAX_LABELS]:
                label = pg.TextItem(text, color=FEATURE_PEN, anchor=(0.5, 1.4))
                label.setPos(col, row)
                label.setZValue(21)
                self.monitor.view.addItem(label)
                self.labels.append(label)
        circle = fitted_circle(result)
        if circle is not None:
            row, col, radius = circle
            angle = np.linspace(0.0, 2.0 * np.pi, 361)
            self.circle.setData(col + radius * np.cos(angle), row + radius * np.sin(angle))
        self.lines_label.setText("<br>".join([*map(escape, result.lines), *self._verdict_lines()]))
        summary = residual_summary(result.residuals)
        self.plot.setVisible(summary is not None)
        self.no_residuals.setText("no residuals for this step")
        self.no_residuals.setVisible(summary is None)
        # the unit also goes here, wrapped: a long one does not fit along the plot's axis
        unit = f" (vertical axis: {result.residual_unit})" if result.residual_unit else ""
        self.residual_label.setText(f"{summary.text()}{unit}" if summary is not None else "")
        if summary is not None:
            self.residuals.setData(summary.index, summary.values)
            self.plot.setLabel("left", result.residual_unit)
            self.plot.setLabel("bottom", result.residual_axis)
            self.plot.enableAutoRange()

    def _verdict_lines(self) -> list[str]:
        """The step's verdict and each figure against its tolerance, coloured by verdict (HTML)."""
        model = self.wizard_.model
        verdict = model.state(self.step.name).verdict if model is not None else None
        if verdict is None or not verdict.checks:
            return []
        lines = [
            f"<b style='color:{VERDICT_COLOURS[verdict.verdict]}'>Verdict: {verdict.verdict.value}</b>"
            f" (against the step's tolerances)"
        ]
        for check in verdict.checks:
            lines.append(
                f"<span style='color:{VERDICT_COLOURS[check.verdict]}'>{escape(check.text())}</span>"
            )
        return lines

    def _replace_hint(self, *_: object) -> None:
        label = self.monitor.readout_label
        label.setText(HINTS.get(label.text(), label.text()))

    def _clear_features(self) -> None:
        self.features.setData([], [])
        self.circle.setData([], [])
        for label in self.labels:
            self.monitor.view.removeItem(label)
        self.labels = []


def _status_text(state: StepState, why_not: str) -> str:
    """One line under the Run button: where the step stands and what the operator does next."""
    if state.status is StepStatus.NOT_RUN:
        return f"Cannot run yet: {why_not}." if why_not else "Prepare the rig as above, then press Run."
    if state.status is StepStatus.STALE:
        return f"Out of date: the {state.stale_because} step was run again after this one. Press Redo."
    return {
        StepStatus.RUNNING: "Running\u2026",
        StepStatus.DONE: "Done. Check the result and its verdict: Next accepts it, Redo measures again.",
        StepStatus.FAILED: "Failed: see the message. Fix the cause, then press Redo.",
    }[state.status]
