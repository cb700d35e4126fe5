"""The calibration wizard: its Qt-free model, then the real wizard in the real window on the virtual stage,
driven through every step (with a redo, a redo that puts a later step out of date, a failed save), cancelled
while a step runs, and on the default stage taking its object out and putting it back."""

from __future__ import annotations

import json
import re
import threading
import time

import numpy as np
import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QWizard

from dualstage.app.models.calibration_wizard_model import (
    CalibrationWizardModel,
    DeviceSettings,
    SphereState,
    StepStatus,
    default_calibration_file,
    failure_text,
    fitted_circle,
    residual_summary,
)
from dualstage.instrument.calibration import calibration_from_dict, load_calibration
from dualstage.instrument.calibration_steps import CalibrationStep, StepResult, Tolerance, Verdict, judge
from dualstage.instrument.errors import DeviceTimeout
from dualstage.instrument.registry import PluginRegistry
from dualstage.plugins.virtual_stage.true_calibration import calibration_for
from dualstage.processing.laser_frame_fit import ray_errors_deg

from .gui_helpers import connect, dialog, set_plan, wait_finished

SCAN = np.array([(x, y) for y in np.linspace(-12000, 12000, 9) for x in np.linspace(-12000, 12000, 9)])
STEPS = tuple(CalibrationStep(name, name.title(), f"do {name}") for name in ("a", "b", "c"))


def _result(name, **fields):
    return StepResult(name, {}, {}, (f"{name} measured",), **fields)


# --- the model ------------------------------------------------------------------------------------------
def test_steps_run_in_order_one_at_a_time_and_the_calibration_is_complete_when_all_succeeded():
    model = CalibrationWizardModel(STEPS, instrument="virtual-stage")
    calls = []
    assert "take the object out of the sphere" in model.why_not_run("a")  # nothing runs with it in
    model.sphere_emptied()
    model.subscribe(lambda: calls.append(model.running))
    assert model.why_not_run("a") == ""
    assert model.why_not_run("b") == "the A step must succeed first"
    with pytest.raises(RuntimeError, match="must succeed first"):
        model.start("b")
    model.start("a")
    assert model.why_not_run("a") == "the A step is running"  # no redo while it runs
    model.succeeded("a", _result("a"))
    for name in ("b", "c"):
        assert not model.complete
        model.start(name)
        model.succeeded(name, _result(name))
    assert model.complete and not model.can_save  # the object is not back yet
    model.object_returned()
    assert model.can_save and "take it out again" in model.why_not_run("a")
    assert calls == ["a", None, "b", None, "c", None, None]  # the view hears of every change
    assert model.summary_lines() == [
        "1. A: done",
        "    a measured",
        "2. B: done",
        "    b measured",
        "3. C: done",
        "    c measured",
    ]
    assert model.source() == "calibration wizard on virtual-stage"
    with pytest.raises(RuntimeError, match="not running"):
        model.succeeded("c", _result("c"))
    with pytest.raises(ValueError, match="not one of a, b, c"):
        model.state("d")


def test_running_a_step_again_puts_every_later_step_that_ran_out_of_date():
    model = CalibrationWizardModel(STEPS, instrument="rig")
    model.sphere_emptied()
    model.start("a")
    model.succeeded("a", _result("a"))
    model.start("b")
    model.failed("b", ValueError("b: too dark"))
    model.start("a")  # redo
    assert model.state("b").status is StepStatus.STALE and model.state("b").stale_because == "A"
    assert model.state("c").status is StepStatus.NOT_RUN  # it never ran: nothing to go out of date
    first = _result("a")
    model.succeeded("a", first)
    assert model.state("a").result is first and model.state("a").runs == 2
    assert model.why_not_run("c") == "the B step must succeed first"
    model.start("b")
    assert model.state("b").error == ""  # the old failure is gone once it runs again
    model.succeeded("b", _result("b"))
    model.start("c")
    model.succeeded("c", _result("c"))
    assert model.complete


def test_a_failure_says_why_and_what_to_do_by_the_kind_of_error():
    model = CalibrationWizardModel(STEPS, instrument="rig")
    model.sphere_emptied()
    model.start("a")
    model.failed("a", ValueError("a: only 3 laser spots found: check that the sphere is empty"))
    state = model.state("a")
    assert state.status is StepStatus.FAILED and "only 3 laser spots" in state.error
    assert "Redo" in state.todo and not model.complete
    assert model.why_not_run("a") == ""  # redo stays available
    reason, todo = failure_text(DeviceTimeout("virtual camera", "grab", "no frame in 2 s"))
    assert reason == "virtual camera: grab: no frame in 2 s" and "cable" in todo
    reason, todo = failure_text(ZeroDivisionError("float division by zero"))
    assert reason.startswith("ZeroDivisionError") and "software" in todo


def test_a_result_outside_its_tolerances_fails_the_step_with_the_figure_named():
    steps = (CalibrationStep("fisheye", "Fisheye", "do it"), CalibrationStep("sphere", "Sphere", "do it"))
    model = CalibrationWizardModel(steps, instrument="rig")
    model.sphere_emptied(had_object=False)  # an empty scene: nothing to put back
    model.start("fisheye")
    good = StepResult("fisheye", {}, {"edge_residual_px": 0.05, "roll_spread_deg": 0.5}, ())
    model.succeeded("fisheye", good, frames=4, seconds=2.0)
    state = model.state("fisheye")
    assert state.status is StepStatus.DONE and state.verdict.verdict is Verdict.WARN  # the roll spread
    assert [c.verdict for c in state.verdict.checks] == [Verdict.PASS, Verdict.WARN]
    assert state.verdict.checks[1].text() == (
        "warn: roll spread over the ports 0.5 deg (pass <= 0.3, warn <= 2 deg)"
    )
    assert model.summary_lines()[0] == "1. Fisheye: done (warn)"
    # 4 frames in 2 s: the sphere step's planned 14 frames take about 7 s
    assert model.seconds_left(lambda name: 14) == pytest.approx(7.0)
    model.start("sphere")
    assert model.seconds_left(lambda name: 14, frames_now=4, seconds_now=2.0) == pytest.approx(5.0)
    bad = StepResult("sphere", {}, {"flat_residual_rel": 0.2, "albedo_uncertainty": 0.001}, ())
    model.succeeded("sphere", bad)
    state = model.state("sphere")
    assert state.status is StepStatus.FAILED and state.result is bad and not model.complete
    assert "flat field residual 20 % (pass <= 3, warn <= 10 %)" in state.error and "Redo" in state.todo
    laser = Tolerance("coverage", "spots found", "", 0.95, 0.5, at_least=True)
    assert [laser.verdict(v) for v in (1.0, 0.6, 0.2, float("nan"))] == [
        Verdict.PASS,
        Verdict.WARN,
        Verdict.FAIL,
        Verdict.FAIL,
    ]
    assert judge(StepResult("dark", {}, {}, ())).verdict is Verdict.PASS  # no figures: nothing to judge


def test_residuals_leave_out_nan_and_a_fitted_circle_is_found_in_the_values():
    summary = residual_summary(np.array([3.0, np.nan, -4.0, np.inf]))
    assert summary.index.tolist() == [0, 2] and summary.values.tolist() == [3.0, -4.0]
    assert summary.rms == pytest.approx(np.sqrt(12.5)) and summary.max_abs == 4.0
    assert summary.text() == "2 residuals: rms 3.54, largest 4"
    assert residual_summary(None) is None
    assert residual_summary(np.array([np.nan])) is None
    circle = StepResult("fisheye", {"cx": 10.5, "cy": 20.0, "radius": 9.0}, {}, ())
    assert fitted_circle(circle) == (20.0, 10.5, 9.0)  # (row, col, radius)
    assert fitted_circle(_result("dark")) is None


def test_the_default_file_is_named_by_the_minute_and_never_replaces_one(tmp_path):
    now = time.strptime("2025-03-07 14:05", "%Y-%m-%d %H:%M")
    assert default_calibration_file(tmp_path, now=now) == tmp_path / "calibration-20250307-1405.json"
    (tmp_path / "calibration-20250307-1405.json").write_text("{}")
    (tmp_path / "calibration-20250307-1405-2.json").write_text("{}")
    assert default_calibration_file(tmp_path, now=now).name == "calibration-20250307-1405-3.json"


def test_the_device_settings_from_before_are_put_back():
    instrument = PluginRegistry().build_instrument(
        "virtual-stage", options={"virtual-stage": {"scene": "empty"}}
    )
    instrument.connect()
    try:
        instrument.camera.set_exposure(2e-3)
        instrument.laser.set_power(1.5e-3)
        instrument.galvo.move(1200, -800)
        instrument.galvo.wait_settled()
        before = DeviceSettings.read(instrument)
        instrument.camera.set_exposure(3e-7)
        instrument.laser.set_power(0.2e-3)
        instrument.laser.set_enabled(True)
        instrument.galvo.move(-20000, 20000)
        before.restore(instrument)
        assert DeviceSettings.read(instrument) == before
        assert not instrument.laser.enabled and instrument.camera.exposure == pytest.approx(2e-3)
    finally:
        instrument.close()


# --- the wizard in the window ----------------------------------------------------------------------------
def _open(qtbot, window):
    action = window.actions_by_key["calibrate"]
    qtbot.waitUntil(action.isEnabled, timeout=5_000)
    action.trigger()
    wizard = window.calibration_wizard
    assert wizard is not None and wizard.isVisible()
    assert wizard.windowModality() is Qt.WindowModality.WindowModal  # the window takes no input meanwhile
    qtbot.waitUntil(lambda: wizard.model is not None, timeout=10_000)
    return wizard


def _click(qtbot, wizard, which):
    button = wizard.button(which)
    assert button.isEnabled(), button.text()
    qtbot.mouseClick(button, Qt.MouseButton.LeftButton)


def _to_first_step(qtbot, wizard):
    """From the introduction past the empty-sphere page (already done: the scene is empty)."""
    _click(qtbot, wizard, QWizard.WizardButton.NextButton)
    assert wizard.currentPage() is wizard.empty_page
    assert "Done: the sphere is empty" in wizard.empty_page.box.state_label.text()
    assert not wizard.empty_page.box.button.isEnabled()
    _click(qtbot, wizard, QWizard.WizardButton.NextButton)


def _run(qtbot, wizard, name):
    """Press Run (or Redo) on the page of step ``name`` and wait until it succeeded or failed."""
    page = wizard.pages[name]
    assert wizard.currentPage() is page
    qtbot.mouseClick(page.run_button, Qt.MouseButton.LeftButton)
    assert wizard.model.running == name and page.progress.isVisible()
    assert not wizard.button(QWizard.WizardButton.NextButton).isEnabled()
    qtbot.waitUntil(lambda: wizard.model.running is None, timeout=60_000)
    assert not page.progress.isVisible()
    return wizard.model.state(name)


def _check_result_shown(wizard, name):
    page, result = wizard.pages[name], wizard.model.state(name).result
    assert page.shown_result is result
    if result.image is not None:
        np.testing.assert_allclose(page.monitor.image_item.image.shape[:2], result.image.shape[:2])
        assert page.view_label.text().startswith("Result")
    xs, ys = page.features.getData()
    assert len(xs) == len(result.features)
    if result.features:
        assert xs[0] == pytest.approx(result.features[0][1]) and ys[0] == pytest.approx(result.features[0][0])
    labelled = [f for f in result.features if f[2]]
    assert [item.toPlainText() for item in page.labels] == [f[2] for f in labelled][: len(page.labels)]
    finite = np.isfinite(result.residuals).sum() if result.residuals is not None else 0
    assert page.plot.isVisible() == (finite > 0)
    assert page.no_residuals.isVisible() == (finite == 0)
    if finite:
        assert len(page.residuals.getData()[0]) == finite
        assert page.plot.getAxis("left").labelText == result.residual_unit
    for line in result.lines:
        assert line in page.lines_label.text()


@pytest.mark.gui
def test_the_wizard_runs_every_step_with_redo_and_saves_the_calibration_it_makes_active(
    qtbot, window, tmp_path
):
    assert not window.actions_by_key["calibrate"].isEnabled()  # no instrument yet
    connected = connect(qtbot, window, scene="empty")
    scans = tmp_path / "scans"  # the data folder the window uses; it does not exist yet
    set_plan(window, scans / "scan-1")
    qtbot.waitUntil(lambda: not window.device_tasks.busy)  # the devices are read here, not in its thread
    before = DeviceSettings.read(connected.instrument)
    previous = window.calibration
    wizard = _open(qtbot, window)
    assert not window.actions_by_key["calibrate"].isEnabled()
    intro = wizard.intro.text.text()
    assert "virtual-stage" in intro and "Now: closed" in intro and "built-in calibration" in intro
    for step in wizard.model.steps:
        assert step.title in intro
    window.start_scan()  # the modal wizard keeps the operator from it; the window refuses it anyway
    qtbot.waitUntil(lambda: dialog("error-dialog") is not None)
    assert "calibration wizard is using the instrument" in dialog("error-dialog").informativeText()
    dialog("error-dialog").accept()
    assert window.session is None

    names = [step.name for step in wizard.model.steps]
    first, second = names[0], names[1]
    _to_first_step(qtbot, wizard)
    assert not wizard.button(QWizard.WizardButton.NextButton).isEnabled()  # not run yet
    assert _run(qtbot, wizard, first).status is StepStatus.DONE
    _check_result_shown(wizard, first)
    old = wizard.model.state(first).result
    assert wizard.pages[first].run_button.text() == "Redo step"
    assert _run(qtbot, wizard, first).status is StepStatus.DONE  # redo on the same page: a new result
    assert wizard.model.state(first).result is not old
    _check_result_shown(wizard, first)

    _click(qtbot, wizard, QWizard.WizardButton.NextButton)
    assert _run(qtbot, wizard, second).status is StepStatus.DONE
    _click(qtbot, wizard, QWizard.WizardButton.BackButton)  # redo the first: the second goes out of date
    assert _run(qtbot, wizard, first).status is StepStatus.DONE
    assert wizard.model.state(second).status is StepStatus.STALE
    _click(qtbot, wizard, QWizard.WizardButton.NextButton)
    assert wizard.currentPage() is wizard.pages[second]
    assert "Out of date" in wizard.pages[second].status_label.text()
    assert not wizard.button(QWizard.WizardButton.NextButton).isEnabled()
    assert _run(qtbot, wizard, second).status is StepStatus.DONE
    _check_result_shown(wizard, second)

    for name in names[2:]:
        _click(qtbot, wizard, QWizard.WizardButton.NextButton)
        assert _run(qtbot, wizard, name).status is StepStatus.DONE, wizard.model.state(name).error
        _check_result_shown(wizard, name)
    assert wizard.pages["laser_frame"].live_shown > 0  # its many frames were shown as they came
    _click(qtbot, wizard, QWizard.WizardButton.NextButton)
    assert wizard.currentPage() is wizard.summary
    for line in wizard.model.summary_lines():
        assert line in wizard.summary.lines_label.text()
    default = wizard.summary.path()
    assert default.parent == scans and re.fullmatch(r"calibration-\d{8}-\d{4}\.json", default.name)

    bad = tmp_path / "no-such-folder" / "rig.json"  # a save error: a dialog naming the file, the wizard stays
    wizard.summary.file_edit.setText(str(bad))
    _click(qtbot, wizard, QWizard.WizardButton.FinishButton)
    qtbot.waitUntil(lambda: dialog("error-dialog") is not None, timeout=10_000)
    assert str(bad) in dialog("error-dialog").text()
    dialog("error-dialog").accept()
    assert wizard.isVisible() and not bad.exists() and window.calibration is previous

    taken = tmp_path / "taken.json"  # an existing file: replaced only if the operator says so
    taken.write_text("{}")
    wizard.summary.file_edit.setText(str(taken))
    _click(qtbot, wizard, QWizard.WizardButton.FinishButton)
    qtbot.waitUntil(lambda: dialog("confirm-dialog") is not None, timeout=10_000)
    assert str(taken) in dialog("confirm-dialog").text()
    dialog("confirm-dialog").reject()
    assert wizard.isVisible() and taken.read_text() == "{}"

    wizard.summary.file_edit.setText(str(default))
    _click(qtbot, wizard, QWizard.WizardButton.FinishButton)
    qtbot.waitUntil(lambda: window.calibration_wizard is None, timeout=10_000)
    qtbot.waitUntil(lambda: window.calibration_file == default, timeout=10_000)
    saved = load_calibration(default)
    assert window.calibration.to_dict() == saved.to_dict() and window.calibration is not previous
    assert saved.source == "calibration wizard on virtual-stage"
    dark = wizard.model.state("dark").result
    assert saved.camera.black_level_dn == pytest.approx(dark.values["black_level_dn"])
    assert json.loads(default.read_text())["fisheye"]["cx"] == pytest.approx(
        wizard.model.state("fisheye").result.values["cx"]
    )
    assert str(default) in window.scan_panel.calibration_label.text()
    qtbot.waitUntil(lambda: not window.device_tasks.busy, timeout=10_000)
    assert DeviceSettings.read(connected.instrument) == before  # the operator's settings are back
    assert window.actions_by_key["calibrate"].isEnabled()


@pytest.mark.gui
def test_cancelling_while_a_step_runs_keeps_the_active_calibration_and_writes_nothing(
    qtbot, window, tmp_path
):
    connected = connect(qtbot, window, scene="empty")
    set_plan(window, tmp_path / "scan-1")
    calibration, file, source = window.calibration, window.calibration_file, window.calibration_source
    qtbot.waitUntil(lambda: not window.device_tasks.busy)
    before = DeviceSettings.read(connected.instrument)
    wizard = _open(qtbot, window)
    names = [step.name for step in wizard.model.steps]
    _to_first_step(qtbot, wizard)
    assert _run(qtbot, wizard, names[0]).status is StepStatus.DONE
    _click(qtbot, wizard, QWizard.WizardButton.NextButton)
    gate, started, run_step = threading.Event(), threading.Event(), wizard.run.run_step

    def held_step(name):  # the step waits in the device thread until the wizard has been cancelled
        started.set()
        gate.wait(30)
        return run_step(name)

    wizard.run.run_step = held_step
    qtbot.mouseClick(wizard.pages[names[1]].run_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(started.is_set)
    assert wizard.model.running == names[1]
    _click(qtbot, wizard, QWizard.WizardButton.CancelButton)  # mid-step: the step finishes, unseen
    assert window.calibration_wizard is None  # closed (and deleted soon: only its Python state is read)
    gate.set()
    qtbot.waitUntil(lambda: not window.device_tasks.busy, timeout=30_000)
    assert window.calibration is calibration and window.calibration_file == file
    assert window.calibration_source == source
    assert list(tmp_path.glob("**/*.json")) == []
    assert wizard.model.state(names[1]).status is StepStatus.RUNNING  # its late result went nowhere
    assert DeviceSettings.read(connected.instrument) == before
    assert window.calibration_wizard is None and window.actions_by_key["calibrate"].isEnabled()


@pytest.mark.gui
def test_on_the_default_stage_the_wizard_takes_the_object_out_and_back_and_recovers_the_truth(
    qtbot, window, tmp_path
):
    connected = connect(qtbot, window)  # the default scene: a glossy ball in the sphere
    contents = connected.instrument.contents
    truth = calibration_from_dict(calibration_for(connected.instrument))
    set_plan(window, tmp_path / "scan-1")
    wizard = _open(qtbot, window)
    _click(qtbot, wizard, QWizard.WizardButton.NextButton)
    page = wizard.empty_page
    assert wizard.currentPage() is page and "holds the object" in page.box.state_label.text()
    assert not wizard.button(QWizard.WizardButton.NextButton).isEnabled()  # not with the object in
    qtbot.mouseClick(page.box.button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: wizard.model.sphere is SphereState.EMPTY, timeout=10_000)
    assert not contents.holds_object and "Done" in page.box.state_label.text()
    for step in wizard.model.steps:
        _click(qtbot, wizard, QWizard.WizardButton.NextButton)
        state = _run(qtbot, wizard, step.name)
        assert state.status is StepStatus.DONE, state.error
        assert state.verdict.verdict is Verdict.PASS, [c.text() for c in state.verdict.checks]
        assert "Verdict: pass" in wizard.pages[step.name].lines_label.text()
    assert wizard.pages["laser_frame"].status_label.text().startswith("Done")
    assert wizard.seconds_left() == 0.0
    _click(qtbot, wizard, QWizard.WizardButton.NextButton)
    assert wizard.currentPage() is wizard.summary
    assert not wizard.button(QWizard.WizardButton.FinishButton).isEnabled()  # the object is still out
    qtbot.mouseClick(wizard.summary.put_back.button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: wizard.model.sphere is SphereState.OBJECT_BACK, timeout=10_000)
    assert contents.holds_object
    target = tmp_path / "rig.json"
    wizard.summary.file_edit.setText(str(target))
    _click(qtbot, wizard, QWizard.WizardButton.FinishButton)
    qtbot.waitUntil(lambda: window.calibration_file == target, timeout=10_000)
    measured = load_calibration(target)
    f, t = measured.fisheye, truth.fisheye
    assert np.hypot(f.cx - t.cx, f.cy - t.cy) < 0.2  # issue 6's floors
    rays = ray_errors_deg(measured.scanner(), truth.scanner(), SCAN)
    assert np.sqrt(np.mean(rays.direction_deg**2)) < 0.05


@pytest.mark.gui
def test_cancelling_with_the_object_out_puts_it_back(qtbot, window):
    connected = connect(qtbot, window)
    wizard = _open(qtbot, window)
    _click(qtbot, wizard, QWizard.WizardButton.NextButton)
    qtbot.mouseClick(wizard.empty_page.box.button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: wizard.model.sphere is SphereState.EMPTY, timeout=10_000)
    assert not connected.instrument.contents.holds_object
    _click(qtbot, wizard, QWizard.WizardButton.CancelButton)
    qtbot.waitUntil(lambda: not window.device_tasks.busy, timeout=10_000)
    assert connected.instrument.contents.holds_object


@pytest.mark.gui
def test_calibrate_is_offered_only_while_no_scan_runs(qtbot, window, tmp_path):
    connect(qtbot, window)
    action = window.actions_by_key["calibrate"]
    assert action.isEnabled()
    set_plan(window, tmp_path / "scan-1")
    window.start_scan()
    assert not action.isEnabled()  # from the moment the scan is being prepared
    wait_finished(qtbot, window)
    # back once the scan thread has ended (it closes the dataset after its last event)
    qtbot.waitUntil(action.isEnabled, timeout=5_000)
    qtbot.mouseClick(window.instrument_panel.connect_button, Qt.MouseButton.LeftButton)  # disconnect
    qtbot.waitUntil(lambda: window.instrument_panel.connected is None, timeout=10_000)
    assert not action.isEnabled()


@pytest.mark.gui
def test_the_instrument_menu_moves_the_object_and_no_scan_starts_while_it_is_out(qtbot, window, tmp_path):
    connected = connect(qtbot, window)
    contents = connected.instrument.contents
    move = window.actions_by_key["sphere_object"]
    assert move.isEnabled() and move.text().startswith("&Take the object out")
    move.trigger()
    qtbot.waitUntil(lambda: not contents.holds_object, timeout=10_000)
    qtbot.waitUntil(lambda: move.text() == "Put the object &back", timeout=5_000)
    set_plan(window, tmp_path / "scan-1")
    window.start_scan()
    qtbot.waitUntil(lambda: dialog("error-dialog") is not None)
    assert "the object is out of the sphere" in dialog("error-dialog").informativeText()
    assert "Put the object back" in dialog("error-dialog").informativeText()
    dialog("error-dialog").accept()
    assert window.session is None
    move.trigger()
    qtbot.waitUntil(lambda: contents.holds_object, timeout=10_000)
    window.start_scan()
    wait_finished(qtbot, window)


@pytest.mark.gui
def test_the_instrument_panel_moves_the_object_and_shows_where_it_is(qtbot, window):
    connected = connect(qtbot, window)
    panel, contents = window.instrument_panel, connected.instrument.contents
    assert panel.sphere_row.isVisibleTo(panel) and "holds the object" in panel.sphere_label.text()
    qtbot.mouseClick(panel.sphere_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: panel.sphere_button.text() == "Put the object back", timeout=10_000)
    assert not contents.holds_object and "the sphere is empty" in panel.sphere_label.text()
    assert window.actions_by_key["sphere_object"].text() == "Put the object &back"
    qtbot.mouseClick(panel.sphere_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: contents.holds_object, timeout=10_000)
    qtbot.mouseClick(panel.connect_button, Qt.MouseButton.LeftButton)  # an empty scene: nothing to move
    qtbot.waitUntil(lambda: panel.connected is None, timeout=10_000)
    connect(qtbot, window, scene="empty")
    assert not panel.sphere_row.isVisibleTo(panel)
    assert not window.actions_by_key["sphere_object"].isEnabled()


@pytest.mark.gui
def test_cancelling_while_the_object_is_being_taken_out_puts_it_back(qtbot, window):
    connected = connect(qtbot, window)
    contents = connected.instrument.contents
    wizard = _open(qtbot, window)
    _click(qtbot, wizard, QWizard.WizardButton.NextButton)
    qtbot.mouseClick(wizard.empty_page.box.button, Qt.MouseButton.LeftButton)
    _click(qtbot, wizard, QWizard.WizardButton.CancelButton)  # before the move's answer came back
    qtbot.waitUntil(lambda: not window.device_tasks.busy, timeout=10_000)
    assert contents.holds_object
