"""The scan-plan editor, driven as an operator drives it: keys typed into the real widgets."""

import re
import shutil
from collections import namedtuple

import pytest

pytest.importorskip("PySide6")

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QComboBox, QFileDialog, QLineEdit, QMessageBox

from dualstage.app.models.plan_text import FIELD_HELP
from dualstage.app.qt.plan_editor import QtPlanEditor
from dualstage.instrument.limits import CameraLimits, LaserLimits
from dualstage.instrument.scan_plan import ScanPlan, load_plan
from dualstage.processing.errors import InputError

pytestmark = pytest.mark.gui
Usage = namedtuple("Usage", "total used free")


@pytest.fixture
def editor(qtbot):
    widget = QtPlanEditor()
    qtbot.addWidget(widget)
    widget.show()
    emitted = []
    widget.plan_changed.connect(emitted.append)
    widget.emitted = emitted  # what plan_changed carried, in order
    return widget


def type_into(qtbot, widget, text):
    """Select what the field holds and type over it, as an operator does."""
    widget.setFocus()
    if isinstance(widget, QComboBox):
        qtbot.keyClicks(widget, text)  # a closed combo box selects the item its typed text starts
        return
    widget.selectAll()
    qtbot.keyClicks(widget, text)


def marked(editor):
    return {path for path, widget in editor.inputs.items() if widget.property("problem")}


def test_shows_the_default_plan_and_it_is_valid(editor):
    assert editor.plan() == ScanPlan()
    assert editor.is_valid()
    assert editor.problems() == []
    assert marked(editor) == set()
    assert editor.problem_label.text() == ""
    assert editor.inputs["exposures"].text() == "200 ns, 500 \u00b5s, 4 ms, 32 ms"
    assert editor.inputs["laser_power_w"].text() == "5 mW"
    assert "200n, 500u, 4m, 32m" in editor.inputs["exposures"].toolTip()  # the tooltip says what it takes


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("abc", r"exposures\[0\]: 'abc' is not a time"),
        ("-1", r"exposures\[0\]: Input should be greater than 0"),
    ],
)
def test_a_bad_exposure_flags_exactly_that_field_until_fixed(editor, qtbot, text, message):
    exposures = editor.inputs["exposures"]
    type_into(qtbot, exposures, text)
    assert editor.plan() is None
    assert not editor.is_valid()
    assert editor.emitted[-1] is None
    assert marked(editor) == {"exposures"}
    assert set(editor.flagged()) == {"exposures"}
    assert exposures.toolTip() == editor.problems()[0]
    assert len(editor.problems()) == 1
    assert re.match(message, editor.problem_label.text())
    assert not editor.save_button.isEnabled()

    type_into(qtbot, exposures, "200n, 4 ms")
    assert marked(editor) == set()
    assert exposures.toolTip() == FIELD_HELP["exposures"]
    assert editor.plan().exposures == (2e-7, 0.004)
    assert editor.emitted[-1] == editor.plan()
    assert editor.problem_label.text() == ""


def test_an_exposure_outside_the_camera_is_flagged(editor, qtbot):
    editor.set_limits(None, CameraLimits(exposure_min=1e-7, exposure_max=1.0), None)
    assert editor.is_valid()
    type_into(qtbot, editor.inputs["exposures"], "200n, 2")
    assert editor.plan() is None
    assert editor.emitted[-1] is None
    assert marked(editor) == {"exposures"}
    assert editor.problems() == ["exposures[1]: 2 s is outside the camera's 1e-07..1 s"]


def test_region_out_of_order_is_flagged_on_the_bounds_it_names(editor, qtbot):
    type_into(qtbot, editor.inputs["region.x_min"], "13000")
    assert editor.inputs["region.x_min"].value() == 13000
    assert marked(editor) == {"region.x_min", "region.x_max"}  # the y bounds are fine and say nothing
    assert editor.inputs["region.y_min"].toolTip() != editor.inputs["region.x_min"].toolTip()
    assert editor.problems() == ["region: x_min must be below x_max"]
    assert editor.plan() is None
    type_into(qtbot, editor.inputs["region.x_min"], "-500")
    assert editor.plan().region.x_min == -500
    assert marked(editor) == set()


def test_hardware_trigger_with_a_point_bracket_is_flagged(editor, qtbot):
    type_into(qtbot, editor.inputs["trigger"], "h")
    assert editor.inputs["trigger"].currentData() == "hardware"
    assert editor.is_valid()
    type_into(qtbot, editor.inputs["bracket"], "po")
    assert editor.inputs["bracket"].currentData() == "point"
    assert set(editor.flagged()) == {"trigger"}
    assert editor.problems() == [
        "trigger: hardware timing needs bracket = 'pass' (one exposure per waveform)"
    ]
    assert editor.emitted[-1] is None


def test_several_wrong_fields_are_flagged_together(editor, qtbot):
    editor.set_limits(None, None, LaserLimits(max_power=0.004))  # the default 5 mW is too much
    type_into(qtbot, editor.inputs["exposures"], "abc")
    type_into(qtbot, editor.inputs["region.y_max"], "-20000")
    type_into(qtbot, editor.inputs["trigger"], "h")
    type_into(qtbot, editor.inputs["bracket"], "po")
    assert set(editor.flagged()) == {"exposures", "region", "trigger", "laser_power_w"}
    assert [p.split(":")[0] for p in editor.problems()] == [
        "region",
        "exposures[0]",
        "laser_power_w",
        "trigger",
    ]
    assert editor.problem_label.text().endswith("(and 3 more: see the marked fields)")


def test_power_is_typed_in_milliwatts_and_zero_is_refused(editor, qtbot):
    type_into(qtbot, editor.inputs["laser_power_w"], "7.5")
    assert editor.plan().laser_power_w == 0.0075
    type_into(qtbot, editor.inputs["laser_power_w"], "0")
    assert editor.problems() == ["laser_power_w: Input should be greater than 0 (got 0.0)"]


def test_estimate_follows_the_grid(editor, qtbot):
    assert "frame format" in editor.estimate_label.text()
    editor.set_frame_format((100, 120, 3), 2, 0.01)
    described = ScanPlan().estimate(
        frame_shape=(100, 120, 3), bytes_per_sample=2, frame_interval_s=0.01, move_s=0
    )
    assert editor.estimate_label.text() == described.describe()
    assert editor.estimate_label.text().startswith("1024 points")
    type_into(qtbot, editor.inputs["rows"], "64")
    assert editor.estimate_label.text().startswith("2048 points, 8192 scan frames (+ 8 dark)")


def test_a_target_without_room_is_flagged(editor, monkeypatch, tmp_path):
    asked = []

    def disk_usage(path, free=1000):
        asked.append(path)
        return Usage(10**12, 10**12 - free, free)

    monkeypatch.setattr(shutil, "disk_usage", disk_usage)
    editor.set_frame_format((480, 640, 3), 1)
    editor.set_target_directory(tmp_path / "scans" / "glossy")  # not made yet: its disk is tmp_path's
    assert asked[-1] == tmp_path
    assert editor.estimate_label.text().endswith(f"; 1.0 kB free at {tmp_path}: will not fit")
    assert editor.estimate_label.property("problem")
    assert not editor.is_valid()
    assert editor.plan() is None
    assert editor.emitted[-1] is None
    raw = (32 * 32 + 2) * 4 * 480 * 640 * 3  # (points + darks) x exposures x bytes per frame
    assert editor.problems() == [
        f"target: {raw / 1e9:.1f} GB of raw frames will not fit in the 1.0 kB free at {tmp_path}: "
        "choose a directory on a larger disk, or scan fewer points or exposures"
    ]
    assert editor.save_button.isEnabled()  # the plan itself is fine

    monkeypatch.setattr(shutil, "disk_usage", lambda path: disk_usage(path, free=10**12))
    editor.set_target_directory(tmp_path)
    assert editor.is_valid()
    assert not editor.estimate_label.property("problem")


def test_save_and_load_round_trip(editor, qtbot, tmp_path):
    type_into(qtbot, editor.inputs["rows"], "17")
    type_into(qtbot, editor.inputs["exposures"], "0.2 \u00b5s, 4m, 1.25e-5")
    type_into(qtbot, editor.inputs["laser_power_w"], "7.5")
    type_into(qtbot, editor.inputs["settle_timeout_s"], "0.25")
    type_into(qtbot, editor.inputs["trigger"], "h")
    type_into(qtbot, editor.inputs["block.1"], "16")
    plan = editor.plan()
    assert plan is not None
    assert (plan.rows, plan.exposures, plan.block) == (17, (2e-7, 0.004, 1.25e-5), (8, 16))
    path = tmp_path / "plan.toml"
    editor.save(path)
    assert load_plan(path) == plan

    other = QtPlanEditor()
    qtbot.addWidget(other)
    assert other.load(path) == plan
    assert other.plan() == plan


def test_the_save_button_writes_a_toml_file(editor, qtbot, monkeypatch, tmp_path):
    monkeypatch.setattr(QFileDialog, "getSaveFileName", lambda *a, **k: (str(tmp_path / "mine"), ""))
    qtbot.mouseClick(editor.save_button, Qt.MouseButton.LeftButton)
    assert load_plan(tmp_path / "mine.toml") == ScanPlan()


def test_saving_an_invalid_plan_is_refused(editor, qtbot, tmp_path):
    type_into(qtbot, editor.inputs["exposures"], "abc")
    with pytest.raises(InputError, match=r"not saved: fix the marked fields first \(exposures\[0\]"):
        editor.save(tmp_path / "plan.toml")
    assert not (tmp_path / "plan.toml").exists()


@pytest.mark.parametrize(
    "case",
    [
        ("rows = 8\nexposures = [-1.0]\n", "exposures.0: Input should be greater than 0"),
        ("rows = 8\nexposure = [0.001]\n", "exposure: unknown field"),
        ("rows = [8\n", "not valid TOML"),
    ],
)
def test_a_broken_file_is_refused_and_the_editor_keeps_its_plan(editor, qtbot, monkeypatch, tmp_path, case):
    text, names = case  # the file, and what the message must name in it
    type_into(qtbot, editor.inputs["cols"], "12")
    before, shown = editor.plan(), editor.inputs["exposures"].text()
    path = tmp_path / "broken.toml"
    path.write_text(text)
    with pytest.raises(InputError) as raised:
        editor.load(path)
    assert str(raised.value).startswith(f"{path}: ")
    assert names in str(raised.value)
    assert "correct the file" in str(raised.value)
    assert editor.plan() == before

    warnings = []
    monkeypatch.setattr(QFileDialog, "getOpenFileName", lambda *a, **k: (str(path), ""))
    monkeypatch.setattr(
        QMessageBox, "warning", lambda parent, title, message: warnings.append((title, message))
    )
    qtbot.mouseClick(editor.load_button, Qt.MouseButton.LeftButton)
    assert warnings == [("Cannot load the scan plan", str(raised.value))]
    assert editor.plan() == before
    assert editor.inputs["exposures"].text() == shown


def test_a_missing_file_is_named(editor, tmp_path):
    with pytest.raises(InputError, match=r"nothing\.toml: cannot read it \(No such file or directory\)"):
        editor.load(tmp_path / "nothing.toml")
    assert editor.plan() == ScanPlan()


def test_set_plan_shows_the_plan_with_one_signal(editor):
    plan = ScanPlan(rows=3, cols=4, exposures=(0.001,), gain=2.0, order="raster", block=(2, 3))
    editor.emitted.clear()
    editor.set_plan(plan)
    assert editor.emitted == [plan]
    assert editor.inputs["order"].currentData() == "raster"
    assert editor.inputs["exposures"].text() == "1 ms"


def test_read_only_while_a_scan_runs(editor):
    editor.set_read_only(True)
    assert not any(widget.isEnabled() for widget in editor.inputs.values())
    assert not editor.load_button.isEnabled()
    assert editor.save_button.isEnabled()
    editor.set_read_only(False)
    assert all(widget.isEnabled() for widget in editor.inputs.values())
    assert isinstance(editor.inputs["exposures"], QLineEdit)
