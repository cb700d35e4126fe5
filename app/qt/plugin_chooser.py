"""Choosing the plugins of the instrument: one instrument plugin, or a galvo, a camera and a laser plugin,
each with its documented options; plugins that failed to load are listed with their error."""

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
    QRadioButton,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from dualstage.instrument.plugin import PluginKind
from dualstage.instrument.registry import PluginRegistry

from ..models.device_session import InstrumentChoice

DEVICE_KINDS = (PluginKind.GALVO, PluginKind.CAMERA, PluginKind.LASER)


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
        layout.addWidget(self.broken_label)

        self._values: dict[str, dict[str, Any]] = {}
        self.whole.toggled.connect(self._mode_changed)
        for combo in (self.instrument_combo, *self.device_combos.values()):
            combo.currentIndexChanged.connect(self._rebuild_options)
        self.options_table.itemChanged.connect(self._option_edited)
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
        table.blockSignals(True)
        table.setRowCount(0)
        names = list(dict.fromkeys(self._selected()))
        for name in names:
            spec = self.registry.info(name).spec
            for option, description in (spec.options if spec else {}).items():
                row = table.rowCount()
                table.insertRow(row)
                key = QTableWidgetItem(option if len(names) == 1 else f"{name}: {option}")
                key.setFlags(Qt.ItemFlag.ItemIsEnabled)
                key.setToolTip(f"{name}: {description}")
                key.setData(Qt.ItemDataRole.UserRole, (name, option))
                value = self._values.get(name, {}).get(option)
                cell = QTableWidgetItem("" if value is None else format_option(value))
                cell.setToolTip(description)
                table.setItem(row, 0, key)
                table.setItem(row, 1, cell)
        table.blockSignals(False)
        self.changed.emit()

    def _option_edited(self, item: QTableWidgetItem) -> None:
        if item.column() != 1:
            return
        name, option = self._option_item(item.row(), 0).data(Qt.ItemDataRole.UserRole)
        text = item.text().strip()
        values = self._values.setdefault(name, {})
        if text:
            values[option] = parse_option(text)
        else:
            values.pop(option, None)
        self.changed.emit()

    def set_option(self, plugin: str, option: str, value: Any) -> None:
        """Set one option as if typed (tests, and the settings)."""
        for row in range(self.options_table.rowCount()):
            if self._option_item(row, 0).data(Qt.ItemDataRole.UserRole) == (plugin, option):
                self._option_item(row, 1).setText(format_option(value))
                return
        raise KeyError(f"{plugin} has no option {option!r} shown")

    def _option_item(self, row: int, column: int) -> QTableWidgetItem:
        """A cell of the options table: ``_rebuild_options`` fills both columns of every row."""
        item = self.options_table.item(row, column)
        assert item is not None, f"options table: no item at row {row}, column {column}"
        return item
