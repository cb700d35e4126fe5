"""The main window's typed settings and status wording: Qt-free models, tested without a window."""

from __future__ import annotations

import json
from pathlib import Path

from dualstage.app.models.display_schedule import CURVES_EVERY, PLOT_ORDER, DisplaySchedule
from dualstage.app.models.scan_start import why_not_start
from dualstage.app.models.scan_status import finished_status, running_status
from dualstage.app.models.window_settings import DEFAULT_SCAN_FOLDER, MonitorSettings, WindowSettings
from dualstage.instrument.engine.states import RunState


def test_an_empty_store_gives_the_defaults() -> None:
    saved = WindowSettings.read({}.get)
    assert saved == WindowSettings()
    assert saved.scan_folder == DEFAULT_SCAN_FOLDER and saved.calibration_file is None
    assert saved.monitors == MonitorSettings()  # every view keeps its own default


def test_what_is_written_reads_back_the_same() -> None:
    settings = WindowSettings(
        instrument_choice={"instrument": "virtual-stage", "options": {"virtual-stage": {"seed": 3}}},
        plan={"rows": 8, "cols": 8},
        scan_folder=Path("/data/scans"),
        calibration_file=Path("/data/rig.json"),
        monitors=MonitorSettings(false_colour=True, grid=False, fisheye_scale="log", progress_mode="rate"),
    )
    store = dict(settings.values())
    assert WindowSettings.read(store.get) == settings
    # QSettings' INI files give strings back: "true"/"false" and JSON text
    as_text = {key: str(value).lower() if isinstance(value, bool) else value for key, value in store.items()}
    assert WindowSettings.read(as_text.get) == settings


def test_values_that_do_not_parse_fall_back_to_the_defaults() -> None:
    store = {
        "instrument/choice": "{not json",
        "scan/plan": json.dumps([1, 2]),
        "scan/folder": "",
        "scan/calibration_file": 7,
        "monitors/grid": "maybe",
        "monitors/fisheye_scale": "",
    }
    assert WindowSettings.read(store.get) == WindowSettings()


def test_an_invalid_plan_leaves_the_saved_one_in_the_store() -> None:
    assert "scan/plan" not in WindowSettings(plan=None).values()


def test_the_status_line_follows_the_state() -> None:
    assert running_status(RunState.PAUSED, "D") == "paused: D (F6 resumes)"
    assert running_status(RunState.PAUSING, "D") is None  # the line stays as it was
    assert (
        finished_status(RunState.DONE, "D") == "complete: D (next: File > Process the finished scan, Ctrl+P)"
    )
    assert finished_status(RunState.IDLE, "D").startswith("aborted: D")
    assert finished_status(RunState.FAILED, "D") == "failed: D"


def test_a_scan_is_refused_for_the_first_thing_missing_and_started_when_nothing_is() -> None:
    def refusal(**changes):
        ready = {"connected": True, "plan_problems": None, "has_output": True, "has_calibration": True}
        return why_not_start(**{**ready, "wizard_open": False, **changes})

    assert refusal() is None
    assert refusal(connected=False, has_output=False).reason == "no instrument is connected"
    bad_plan = refusal(plan_problems=["rows: must be at least 1"])
    assert bad_plan.reason == "rows: must be at least 1" and "red" in bad_plan.todo
    assert refusal(has_calibration=False).reason == "no calibration is active"
    assert refusal(wizard_open=True).reason.startswith("the calibration wizard")


def test_one_monitor_redraws_per_tick_and_each_plot_gets_its_turn() -> None:
    schedule = DisplaySchedule()
    ticks = [schedule.next() for _ in range(4 * CURVES_EVERY * len(PLOT_ORDER))]
    kinds = [t.kind for t in ticks]
    assert kinds.count("frame") > kinds.count("record") > 0
    assert [t.plot for t in ticks if t.kind == "curves"][: len(PLOT_ORDER)] == list(PLOT_ORDER)
