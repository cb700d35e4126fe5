"""What the engine puts right on every exit, and a calibration cancel that must not be lost."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dualstage.instrument.calibration import calibration_from_dict
from dualstage.instrument.calibration_procedure import CalibrationRun
from dualstage.instrument.calibration_steps import CalibrationCancelled
from dualstage.instrument.devices import TriggerMode
from dualstage.instrument.engine import messages as m
from dualstage.instrument.engine.engine import RunEngine
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.plan import Messages, Plan
from dualstage.instrument.engine.states import RunState
from dualstage.instrument.errors import DeviceDisconnected
from dualstage.instrument.scan_runner import ScanRunner
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage
from dualstage.plugins.virtual_stage.true_calibration import calibration_for

from ..test_scan_runner import _setup

CAMERA = {"width": 32, "height": 32, "cx": 16.2, "cy": 15.8, "radius": 15.0}


@pytest.fixture
def instrument():
    stage = build_virtual_stage(stage_config({"scene": "empty", "seed": 2, "camera": CAMERA}))
    stage.connect()
    yield stage
    stage.close()


def test_a_waveform_that_fails_leaves_the_camera_on_its_software_trigger(instrument) -> None:
    def plan() -> Messages[None]:
        yield m.Beam(on=True)
        yield m.PlayWaveform(np.zeros((3, 2), dtype=np.int32), 0.002, 0.1, 0.5, label="play block (0, 0)")
        raise ValueError("the plan failed after its waveform")

    with pytest.raises(ValueError, match="after its waveform"):
        RunEngine(instrument).run(Plan("waveform", plan()))
    assert instrument.camera.trigger_mode is TriggerMode.SOFTWARE and not instrument.laser.enabled
    instrument.camera.grab(timeout=1.0)  # a software grab works again


def test_a_beam_already_on_is_not_switched_on_again(instrument, monkeypatch) -> None:
    laser, calls = instrument.laser, []
    original = laser.set_enabled
    monkeypatch.setattr(laser, "set_enabled", lambda on, **kw: (calls.append(on), original(on, **kw))[1])

    def plan() -> Messages[float]:
        yield m.Beam(on=True)
        yield m.Beam(on=True)  # the wall lit again by a later part of the plan
        return (yield m.Beam(on=True, power_w=laser.power / 2))  # only the power changes

    power = RunEngine(instrument).run(Plan("beam", plan()))
    assert calls == [True, False]  # on once, off at the end
    assert power == pytest.approx(laser.power)


def test_dark_frames_resumed_after_a_fault_are_taken_with_the_laser_off(tmp_path: Path, monkeypatch) -> None:
    stage, plan, dataset, calibration = _setup(tmp_path, dark_frames=3)
    camera, original, grabs = stage.camera, stage.camera.grab, []

    def grab(**kwargs: Any):
        grabs.append(stage.laser.enabled)
        if len(grabs) == 2:  # the second dark frame of the first exposure
            raise DeviceDisconnected(camera.name, "grab", "cable pulled")
        return original(**kwargs)

    monkeypatch.setattr(camera, "grab", grab)

    def listen(event: RunEvent) -> None:
        if event.state is RunState.PAUSED:
            runner.resume()  # the operator plugged the cable back in

    runner = ScanRunner(stage, plan, dataset, calibration, listener=listen)
    assert runner.run() is RunState.DONE
    assert grabs[:4] == [False, False, False, False]  # every dark grab dark, the one after the fault too
    stage.close()


def test_a_cancel_before_a_step_starts_stops_it_before_anything_moves(instrument) -> None:
    run = CalibrationRun(instrument, calibration_from_dict(calibration_for(instrument)))
    run.run_step("dark")
    run.cancel()  # the wizard closed while no step ran (the next was queued)
    moves = instrument.galvo.rig.move_count
    with pytest.raises(CalibrationCancelled):
        run.run_step("fisheye")
    assert instrument.galvo.rig.move_count == moves and not instrument.laser.enabled
