"""The device chooser shows each option's default and choices, and refuses a bad value before Connect."""

from __future__ import annotations

import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QComboBox, QLineEdit

from dualstage.plugins.virtual_stage.config import SCENES, default_dict

from .gui_helpers import connect, dialog

pytestmark = pytest.mark.gui


def test_defaults_are_shown_and_choices_are_a_drop_down(qtbot, window):
    chooser = window.instrument_panel.chooser
    shipped = default_dict()
    seed = chooser.option_editor("virtual-stage", "seed")
    assert isinstance(seed, QLineEdit)
    assert seed.text() == "" and seed.placeholderText() == str(shipped["seed"])
    scene = chooser.option_editor("virtual-stage", "scene")
    assert isinstance(scene, QComboBox)
    items = [scene.itemText(i) for i in range(scene.count())]
    assert items == [f"default ({shipped['scene']})", *SCENES]
    realtime = chooser.option_editor("virtual-stage", "realtime")
    assert [realtime.itemText(i) for i in range(realtime.count())] == ["default (false)", "false", "true"]
    assert isinstance(chooser.option_editor("virtual-stage", "config"), QLineEdit)  # a plain description
    scene.setCurrentIndex(items.index("mirror-sphere"))
    realtime.setCurrentIndex(2)
    assert chooser.choice().options == {"virtual-stage": {"scene": "mirror-sphere", "realtime": True}}
    scene.setCurrentIndex(0)  # back to the default: not given at all
    assert chooser.choice().options == {"virtual-stage": {"realtime": True}}


def test_a_value_the_option_does_not_allow_is_refused_before_connect(qtbot, window):
    chooser = window.instrument_panel.chooser
    seed = chooser.option_editor("virtual-stage", "seed")
    qtbot.keyClicks(seed, "1.5")
    assert chooser.problem_label.isVisible()
    assert chooser.problem_label.text() == "virtual-stage: option seed must be an integer, not 1.5"
    assert chooser.problems() == [chooser.problem_label.text()]
    qtbot.mouseClick(window.instrument_panel.connect_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dialog("error-dialog") is not None, timeout=5_000)
    box = dialog("error-dialog")
    assert "not valid" in box.text() and "seed must be an integer, not 1.5" in box.informativeText()
    box.accept()
    assert window.instrument_panel.connected is None
    assert window.instrument_panel.indicators["galvo"].state.value == "disconnected"
    # a remembered scene the plugin does not have is shown, and marked
    chooser.set_option("virtual-stage", "scene", "teapot")
    assert "scene must be one of empty, diffuse-sphere" in chooser.problem_label.text()
    chooser.set_option("virtual-stage", "scene", "glass-sphere")
    seed.selectAll()
    qtbot.keyClicks(seed, "7")
    assert chooser.problems() == [] and not chooser.problem_label.isVisible()
    connected = connect(qtbot, window)
    assert connected.choice.options == {"virtual-stage": {"seed": 7, "scene": "glass-sphere"}}
