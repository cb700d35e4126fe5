"""Choosing the plugins of the instrument: one instrument plugin, or a galvo, a camera and a laser plugin,
each with its documented options; plugins that failed to load are listed with their error.

An option the plugin declares with a default shows it greyed in its empty cell (``OptionSpec.default``); one
with a list of choices is a drop-down of them, led by "default (...)"; a value the option does not allow (a
seed of 1.5, a scene the plugin does not have) is marked red and said under the table, and ``problems()``
lists them, so the instrument panel refuses to connect with a message instead of failing in the plugin.
"""

from __future__ import annotations

import html
import json
from typing import Any

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QButtonGroup,
    QComboBox,
    QFormLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QRadioButton,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from dualstage.instrument.plugin import OptionSpec, PluginKind
from dualstage.instrument.registry import PluginRegistry

from ..models.device_session import InstrumentChoice

DEVICE_KINDS = (PluginKind.GALVO, PluginKind.CAMERA, PluginKind.LASER)
INVALID_STYLE = "color: #c62828;"


def parse_option(text: str) -> Any:
    """An option's value as typed: JSON when it parses (numbers, true, lists), else the text itself."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def format_option(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value)


class QtPluginChooser(QWidget):
    """See the module docstring; ``choice()`` is what the operator picked, ``changed`` fires on any edit."""

    changed = Signal()

    def __init__(self, registry: PluginRegistry, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.registry = registry
        self.whole = QRadioButton("One instrument plugin")
        self.separate = QRadioButton("Separate galvo, camera and laser")
        group = QButtonGroup(self)
        group.addButton(self.whole)
        group.addButton(self.separate)
        self.instrument_combo = self._combo(PluginKind.INSTRUMENT)
        self.device_combos = {kind: self._combo(kind) for kind in DEVICE_KINDS}
        self.options_table = QTableWidget(0, 2)
        self.options_table.setHorizontalHeaderLabels(["option", "value"])
        self.options_table.horizontalHeader().setSectionResizeMode(1, QHeaderView.ResizeMode.Stretch)
        self.options_table.verticalHeader().hide()
        self.options_table.setMaximumHeight(190)  # the virtual stage's five options without a scroll bar
        self.problem_label = QLabel()
        self.problem_label.setObjectName("option-problems")
        self.problem_label.setWordWrap(True)
        self.problem_label.setStyleSheet(INVALID_STYLE)
        self.problem_label.setVisible(False)
        self.broken_label = QLabel()
        self.broken_label.setObjectName("broken-plugins")
        self.broken_label.setWordWrap(True)
        self.broken_label.setStyleSheet("color: #b00020")
        self.broken_label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self._show_broken()

        form = QFormLayout()
        form.addRow(self.whole)
        form.addRow("instrument", self.instrument_combo)
        form.addRow(self.separate)
        for kind, combo in self.device_combos.items():
            form.addRow(kind.value, combo)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addLayout(form)
        note = QLabel("Plugin options (JSON values or text; hover for what each does):")
        note.setWordWrap(True)
        layout.addWidget(note)
        layout.addWidget(self.options_table)
        layout.addWidget(self.problem_label)
        layout.addWidget(self.broken_label)

        self._values: dict[str, dict[str, Any]] = {}
        self._editors: dict[tuple[str, str], QLineEdit | QComboBox] = {}
        self.whole.toggled.connect(self._mode_changed)
        for combo in (self.instrument_combo, *self.device_combos.values()):
            combo.currentIndexChanged.connect(self._rebuild_options)
        self.set_choice(InstrumentChoice())

    def _combo(self, kind: PluginKind) -> QComboBox:
        combo = QComboBox()
        for info in self.registry.plugins:
            if info.loaded and info.kind is kind:
                combo.addItem(info.name)
                combo.setItemData(combo.count() - 1, info.summary, Qt.ItemDataRole.ToolTipRole)
        return combo

    def _show_broken(self) -> None:
        broken = [p for p in self.registry.plugins if not p.loaded]
        lines = [f"<b>{html.escape(p.name)}</b> did not load: {html.escape(p.error or '')}" for p in broken]
        if broken:
            lines.append("The others work. Fix or uninstall the broken one: dualstage plugins --verbose")
        self.broken_label.setText("<br>".join(lines))
        self.broken_label.setVisible(bool(broken))

    # --- the choice -------------------------------------------------------------------------------
    def set_choice(self, choice: InstrumentChoice) -> None:
        """Show ``choice`` (names not installed are left at the first available plugin)."""
        self._values = {name: dict(opts) for name, opts in choice.options.items()}
        whole = choice.instrument is not None
        (self.whole if whole else self.separate).setChecked(True)
        if whole:
            self._select(self.instrument_combo, choice.instrument)
        else:
            for kind, name in zip(DEVICE_KINDS, (choice.galvo, choice.camera, choice.laser), strict=True):
                self._select(self.device_combos[kind], name)
        self._mode_changed()

    @staticmethod
    def _select(combo: QComboBox, name: str | None) -> None:
        index = combo.findText(name or "")
        if index >= 0:
            combo.setCurrentIndex(index)

    def choice(self) -> InstrumentChoice:
        names = self._selected()
        options = {name: dict(self._values.get(name, {})) for name in names if self._values.get(name)}
        if self.whole.isChecked():
            return InstrumentChoice(instrument=names[0] if names else None, options=options)
        galvo, camera, laser = (self.device_combos[k].currentText() or None for k in DEVICE_KINDS)
        return InstrumentChoice(instrument=None, galvo=galvo, camera=camera, laser=laser, options=options)

    def _selected(self) -> list[str]:
        if self.whole.isChecked():
            name = self.instrument_combo.currentText()
            return [name] if name else []
        return [c.currentText() for c in self.device_combos.values() if c.currentText()]

    def _mode_changed(self) -> None:
        whole = self.whole.isChecked()
        self.instrument_combo.setEnabled(whole)
        for combo in self.device_combos.values():
            combo.setEnabled(not whole)
        self._rebuild_options()

    def _rebuild_options(self) -> None:
        table = self.options_table
        table.setRowCount(0)
        self._editors = {}
        names = list(dict.fromkeys(self._selected()))
        for name in names:
            spec = self.registry.info(name).spec
            for option, option_spec in (spec.option_specs if spec else {}).items():
                row = table.rowCount()
                table.insertRow(row)
                key = QTableWidgetItem(option if len(names) == 1 else f"{name}: {option}")
                key.setFlags(Qt.ItemFlag.ItemIsEnabled)
                key.setToolTip(f"{name}: {option_spec.description}")
                key.setData(Qt.ItemDataRole.UserRole, (name, option))
                table.setItem(row, 0, key)
                editor = self._editor(name, option, option_spec, self._values.get(name, {}).get(option))
                table.setCellWidget(row, 1, editor)
                self._editors[(name, option)] = editor
        self._show_problems()
        self.changed.emit()

    def _editor(self, name: str, option: str, spec: OptionSpec, value: Any) -> QLineEdit | QComboBox:
        """The value cell of one option: a drop-down of its choices, or a line with its default greyed."""
        default = "" if spec.default is None else format_option(spec.default)
        editor: QLineEdit | QComboBox
        if spec.choices:
            editor = QComboBox()
            editor.addItem(f"default ({default})" if default else "not set", None)
            for choice in spec.choices:
                editor.addItem(format_option(choice), choice)
            if value is not None:
                index = editor.findData(value)
                if index < 0:  # a remembered value the plugin no longer offers: shown, and marked
                    editor.addItem(format_option(value), value)
                    index = editor.count() - 1
                editor.setCurrentIndex(index)
            editor.currentIndexChanged.connect(
                lambda _, e=editor: self._option_edited(name, option, e.currentData())
            )
        else:
            editor = QLineEdit("" if value is None else format_option(value))
            editor.setPlaceholderText(default)
            editor.textChanged.connect(
                lambda text: self._option_edited(
                    name, option, parse_option(text.strip()) if text.strip() else None
                )
            )
        editor.setFrame(False)
        editor.setToolTip(spec.description + (f" (default {default})" if default else ""))
        return editor

    def _option_edited(self, name: str, option: str, value: Any) -> None:
        values = self._values.setdefault(name, {})
        if value is None:
            values.pop(option, None)
        else:
            values[option] = value
        self._show_problems()
        self.changed.emit()

    def problems(self) -> list[str]:
        """What is wrong with the options given (``"virtual-stage: seed must be an integer, not 1.5"``)."""
        out = []
        for name in dict.fromkeys(self._selected()):
            spec = self.registry.info(name).spec
            specs = spec.option_specs if spec else {}
            for option, value in self._values.get(name, {}).items():
                problem = specs[option].problem(value) if option in specs else None
                if problem is not None:
                    out.append(f"{name}: option {option} {problem}")
        return out

    def _show_problems(self) -> None:
        problems = self.problems()
        for (name, option), editor in self._editors.items():
            bad = any(p.startswith(f"{name}: option {option} ") for p in problems)
            editor.setStyleSheet(INVALID_STYLE if bad else "")
        self.problem_label.setText("\n".join(problems))
        self.problem_label.setVisible(bool(problems))

    def set_option(self, plugin: str, option: str, value: Any) -> None:
        """Set one option as if typed or chosen (tests, and the settings)."""
        editor = self._editors.get((plugin, option))
        if editor is None:
            raise KeyError(f"{plugin} has no option {option!r} shown")
        if isinstance(editor, QLineEdit):
            editor.setText(format_option(value))
            return
        index = editor.findData(value)
        if index < 0:
            editor.addItem(format_option(value), value)
            index = editor.count() - 1
        editor.setCurrentIndex(index)

    def option_editor(self, plugin: str, option: str) -> QLineEdit | QComboBox:
        """The value cell of ``plugin``'s ``option`` (a drop-down where the option has choices)."""
        return self._editors[(plugin, option)]
