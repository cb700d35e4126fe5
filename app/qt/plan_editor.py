"""The scan-plan editor: a form of every ``ScanPlan`` field, checked as the operator types.

Each edit rebuilds the plan from the form and runs ``plan_text.check_plan`` (``plan_from_dict``, then the
plan's ``problems`` against the instrument's limits), marks every field it names (a red border and the
message as its tooltip) and says the first problem under the form. The estimate (points, frames, time,
raw bytes) is shown beside the free space where the dataset will go. The editor keeps no plan of its own:
the form is the plan, ``plan()`` reads it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QComboBox,
    QDoubleSpinBox,
    QFileDialog,
    QFormLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QMessageBox,
    QPushButton,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from dualstage.instrument.limits import CameraLimits, GalvoLimits, LaserLimits
from dualstage.instrument.scan_plan import ScanPlan
from dualstage.processing.errors import InputError

from ..models.plan_text import (
    FIELD_HELP,
    FIELDS,
    PlanCheck,
    check_plan,
    estimate_text,
    field_choices,
    field_range,
    flat_fields,
    format_exposures,
    nested_fields,
    parse_exposures,
    read_plan_file,
    write_plan_file,
)

#: The form: group boxes of (dotted plan path, label); ``block`` is one row of two spin boxes.
_GROUPS = (
    (
        "Grid",
        (
            ("rows", "Rows"),
            ("cols", "Columns"),
            ("order", "Order"),
            ("block", "Block (rows \u00d7 cols)"),
        ),
    ),
    (
        "Region (galvo command units)",
        (
            ("region.x_min", "x min"),
            ("region.x_max", "x max"),
            ("region.y_min", "y min"),
            ("region.y_max", "y max"),
        ),
    ),
    (
        "Exposure",
        (
            ("exposures", "Exposures"),
            ("bracket", "Bracket"),
            ("laser_power_w", "Laser power"),
            ("gain", "Gain"),
            ("dark_frames", "Dark frames"),
        ),
    ),
    (
        "Timing",
        (
            ("trigger", "Trigger"),
            ("retries", "Retries"),
            ("settle_timeout_s", "Settle timeout"),
            ("grab_timeout_s", "Grab timeout"),
        ),
    ),
)
#: Inputs shown in other units than the plan's: path -> (form units per plan unit, suffix).
_UNITS = {"laser_power_w": (1e3, " mW"), "settle_timeout_s": (1.0, " s"), "grab_timeout_s": (1.0, " s")}
_DEFAULTS = flat_fields(ScanPlan().to_dict())  # an integer default makes an integer spin box
_UNBOUNDED = 1e6  # the spin box's top where the model sets none (1 kW of laser, a gain of a million)
_STYLE = """
QSpinBox[problem="true"], QDoubleSpinBox[problem="true"], QLineEdit[problem="true"],
QComboBox[problem="true"] { border: 2px solid #d22; }
QLabel[problem="true"], QLabel#problem_label { color: #d22; }
"""
_TOML_FILTER = "Scan plans (*.toml);;All files (*)"


class _Number(QDoubleSpinBox):
    """A spin box of many decimals that shows only the digits a value needs (5 mW, not 5.000000 mW), so
    that a loaded plan's values survive the form unrounded."""

    def textFromValue(self, value: float) -> str:
        text = super().textFromValue(value)
        point = self.locale().decimalPoint()
        return text.rstrip("0").rstrip(point) if point in text else text


class QtPlanEditor(QWidget):
    """Edits a ``ScanPlan``; ``plan_changed`` carries the plan, or None while anything stops it.

    ``inputs`` maps each dotted plan path (``"rows"``, ``"region.x_min"``, ``"block.0"``, ``"exposures"``)
    to its input widget.
    """

    plan_changed = Signal(object)

    def __init__(self, plan: ScanPlan | None = None, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setStyleSheet(_STYLE)
        self._limits: tuple[GalvoLimits | None, CameraLimits | None, LaserLimits | None] = (None, None, None)
        self._frame: tuple[tuple[int, int, int] | None, int, float] = (None, 1, 0.0)
        self._target: Path | None = None
        self._check = PlanCheck(None)
        self._disk: list[str] = []  # the target's problem: the plan is fine, the disk is not
        self._setting = False
        self._directory = Path.cwd()
        self.inputs: dict[str, QWidget] = {}
        layout = QVBoxLayout(self)
        self._boxes = [self._group(title, rows) for title, rows in _GROUPS]
        for box in self._boxes:
            layout.addWidget(box)
        self.estimate_label, self.problem_label = QLabel(), QLabel()
        self.problem_label.setObjectName("problem_label")
        self.load_button, self.save_button = QPushButton("Load\u2026"), QPushButton("Save\u2026")
        self.load_button.clicked.connect(self.ask_load)
        self.save_button.clicked.connect(self.ask_save)
        buttons = QHBoxLayout()
        for widget, lines in ((self.estimate_label, 3), (self.problem_label, 2)):
            widget.setWordWrap(True)
            # room for the longest text kept always: a message coming and going must not move the form
            widget.setMinimumHeight(lines * widget.fontMetrics().lineSpacing() + 4)
            widget.setAlignment(Qt.AlignmentFlag.AlignTop | Qt.AlignmentFlag.AlignLeft)
            layout.addWidget(widget)
        for button in (self.load_button, self.save_button):
            buttons.addWidget(button)
        buttons.addStretch()
        layout.addLayout(buttons)
        layout.addStretch()
        self.set_plan(plan or ScanPlan())

    # --- the form ------------------------------------------------------------------------------------
    def _group(self, title: str, rows: tuple[tuple[str, str], ...]) -> QGroupBox:
        box = QGroupBox(title)
        form = QFormLayout(box)
        for path, label in rows:
            if path == "block":
                pair = QHBoxLayout()
                pair.addWidget(self._input("block.0"))
                pair.addWidget(QLabel("\u00d7"))
                pair.addWidget(self._input("block.1"))
                form.addRow(label, pair)
            else:
                form.addRow(label, self._input(path))
        return box

    def _input(self, path: str) -> QWidget:
        name = path.partition(".")[0]
        widget: QWidget
        if name == "exposures":
            widget = QLineEdit()
            widget.setPlaceholderText("200n, 500u, 4m, 32m")
            widget.textChanged.connect(self._revalidate)
        elif choices := field_choices(name):
            widget = QComboBox()
            for value in choices:
                widget.addItem(value, value)
            widget.currentIndexChanged.connect(self._revalidate)
        else:
            # The model's bounds are the spin box's ends, exclusive ones (> 0) included: typing 0 is then
            # refused by the plan, in words, rather than silently by the spin box.
            low, high = field_range(path)
            scale, suffix = _UNITS.get(path, (1.0, ""))
            if isinstance(_DEFAULTS[path], int):  # every integer field is bounded on both sides
                widget = QSpinBox()
                widget.setRange(int(low or 0), int(high or 0))
            else:
                widget = _Number()
                widget.setDecimals(6)
                widget.setRange((low or 0.0) * scale, high * scale if high is not None else _UNBOUNDED)
            widget.setSuffix(suffix)
            widget.valueChanged.connect(self._revalidate)
        widget.setToolTip(FIELD_HELP[name])
        self.inputs[path] = widget
        return widget

    # --- plan in, plan out ---------------------------------------------------------------------------
    def set_plan(self, plan: ScanPlan) -> None:
        """Show ``plan`` in the form (also while read-only: the program may show another plan)."""
        values = flat_fields(plan.to_dict())
        self._setting = True  # one check and one plan_changed, once the whole form holds the new plan
        try:
            for path, widget in self.inputs.items():
                if isinstance(widget, QLineEdit):
                    widget.setText(format_exposures(tuple(values[path])))
                elif isinstance(widget, QComboBox):
                    widget.setCurrentIndex(widget.findData(values[path]))
                elif isinstance(widget, QSpinBox | QDoubleSpinBox):
                    widget.setValue(values[path] * _UNITS.get(path, (1.0, ""))[0])
        finally:
            self._setting = False
        self._revalidate()

    def _form(self) -> tuple[dict[str, Any], dict[str, str]]:
        """The plan's fields as the form holds them, and the message of each field whose text is no
        value (flagged so without asking the model)."""
        values: dict[str, Any] = {}
        unparsed: dict[str, str] = {}
        for path, widget in self.inputs.items():
            if isinstance(widget, QLineEdit):
                try:
                    values[path] = list(parse_exposures(widget.text()))
                except ValueError as exc:
                    unparsed[path] = str(exc)
            elif isinstance(widget, QComboBox):
                values[path] = widget.currentData()
            elif isinstance(widget, QSpinBox | QDoubleSpinBox):
                values[path] = widget.value() / _UNITS.get(path, (1.0, ""))[0]
        data = nested_fields(values)
        return data, unparsed

    def plan(self) -> ScanPlan | None:
        """The plan in the form, or None while anything stops it (a field, a limit, the disk)."""
        return None if self._disk else self._check.runnable

    def problems(self) -> list[str]:
        """Every current message in the plan's field order, then the target's; each starts with its field
        (or ``target``)."""
        found = self._check.problems
        return [m for name in (*FIELDS, "") for m in found.get(name, [])] + self._disk

    def flagged(self) -> dict[str, str]:
        """The plan fields marked on the form, each with its messages, one a line (the tooltip)."""
        return {name: "\n".join(m) for name, m in self._check.problems.items() if name in FIELDS}

    def is_valid(self) -> bool:
        return self.plan() is not None

    # --- what the plan is checked against --------------------------------------------------------------
    def set_limits(
        self, galvo: GalvoLimits | None, camera: CameraLimits | None, laser: LaserLimits | None
    ) -> None:
        """The instrument's limits (None: that device is not checked)."""
        self._limits = (galvo, camera, laser)
        self._revalidate()

    def set_frame_format(
        self, shape: tuple[int, int, int] | None, bytes_per_sample: int, frame_interval_s: float = 0.0
    ) -> None:
        """The camera's frames, shape (H, W, C) and bytes per sample, and its shortest time between frames,
        seconds (shape None: no camera, no estimate)."""
        self._frame = (shape, bytes_per_sample, frame_interval_s)
        self._revalidate()

    def set_target_directory(self, path: Path | None) -> None:
        """Where the dataset will be written (need not exist yet); its raw frames must fit on that disk."""
        self._target = path
        self._revalidate()

    def set_read_only(self, read_only: bool) -> None:
        """While a scan runs the plan cannot change: every input and Load are disabled (Save stays)."""
        for widget in (*self._boxes, self.load_button):
            widget.setEnabled(not read_only)

    # --- checking ----------------------------------------------------------------------------------------
    def _revalidate(self) -> None:
        if self._setting:
            return
        data, unparsed = self._form()
        galvo, camera, laser = self._limits
        self._check = check_plan(data, unparsed=unparsed, galvo=galvo, camera=camera, laser=laser)
        self._update_estimate()
        for path, widget in self.inputs.items():
            messages = _messages_for(path, self._check.problems.get(path.partition(".")[0]) or [])
            _mark(widget, bool(messages))
            widget.setToolTip("\n".join(messages) if messages else FIELD_HELP[path.partition(".")[0]])
        problems = self.problems()
        more = f" (and {len(problems) - 1} more: see the marked fields)" if len(problems) > 1 else ""
        self.problem_label.setText(problems[0] + more if problems else "")
        self.save_button.setEnabled(self._check.plan is not None)
        self.plan_changed.emit(self.plan())

    def _update_estimate(self) -> None:
        shape, bytes_per_sample, interval = self._frame
        text, disk = estimate_text(self._check.plan, shape, bytes_per_sample, interval, self._target)
        self._disk = [disk] if disk else []
        self.estimate_label.setText(text)
        _mark(self.estimate_label, bool(disk))

    # --- files -------------------------------------------------------------------------------------------
    def load(self, path: Path) -> ScanPlan:
        """Read a TOML plan into the form. ``InputError`` naming the file, the field and what to do; the
        form is unchanged then."""
        plan = read_plan_file(path)
        self.set_plan(plan)
        return plan

    def save(self, path: Path) -> None:
        """Write the form's plan as TOML (limits aside: a file may go to another instrument).
        ``InputError`` naming the file when a field is wrong or the file cannot be written."""
        plan = self._check.plan
        if plan is None:
            raise InputError(f"{path}: not saved: fix the marked fields first ({self.problems()[0]})")
        write_plan_file(path, plan)

    def ask_load(self) -> None:
        """Ask for a plan file and load it (File > Load plan)."""
        name, _ = QFileDialog.getOpenFileName(self, "Load scan plan", str(self._directory), _TOML_FILTER)
        if name:
            self._directory = Path(name).parent
            self._report(self.load, Path(name), "Cannot load the scan plan")

    def ask_save(self) -> None:
        """Ask for a file and save the plan to it (File > Save plan)."""
        name, _ = QFileDialog.getSaveFileName(self, "Save scan plan", str(self._directory), _TOML_FILTER)
        if name:
            path = Path(name) if Path(name).suffix else Path(name).with_suffix(".toml")
            self._directory = path.parent
            self._report(self.save, path, "Cannot save the scan plan")

    def _report(self, action: Callable[[Path], object], path: Path, title: str) -> bool:
        """Run a file action; its ``InputError`` becomes a warning box (the methods raise, for tests)."""
        try:
            action(path)
        except InputError as exc:
            QMessageBox.warning(self, title, str(exc))
            return False
        return True


def _mark(widget: QWidget, problem: bool) -> None:
    """Set the ``problem`` property the style sheet draws; re-polish only on a change (polish is slow)."""
    if bool(widget.property("problem")) != problem:
        widget.setProperty("problem", problem)
        widget.style().unpolish(widget)
        widget.style().polish(widget)


def _messages_for(path: str, messages: list[str]) -> list[str]:
    """The messages that concern the input at ``path``: of the region's, an x bound gets those about x
    (and those about the whole region), a y bound those about y."""
    name, _, part = path.partition(".")
    if name != "region" or not part:
        return messages
    axis, other = part[0], "y" if part[0] == "x" else "x"
    return [m for m in messages if f"{axis}_" in m or f"{other}_" not in m]
