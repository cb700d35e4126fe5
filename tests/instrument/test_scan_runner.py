"""The scan runner on the virtual stage into real Zarr datasets: complete, pause, abort, resume, faults."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dualstage.instrument.calibration import calibration_from_dict
from dualstage.instrument.dataset import Dataset, DatasetWriteError, Layout, StagedWrite
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.states import Reason, RunState
from dualstage.instrument.errors import DeviceDisconnected
from dualstage.instrument.scan_plan import ScanPlan
from dualstage.instrument.scan_runner import ScanRunner
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage
from dualstage.plugins.virtual_stage.true_calibration import calibration_for

CAMERA = {"width": 64, "height": 64, "cx": 32.4, "cy": 31.7, "radius": 30.5}


def _setup(tmp_path: Path, name: str = "scan", camera: dict[str, Any] | None = None, **plan_fields: Any):
    config = stage_config({"scene": "diffuse-sphere", "seed": 3, "camera": {**CAMERA, **(camera or {})}})
    instrument = build_virtual_stage(config)
    calibration = calibration_from_dict(calibration_for(instrument))
    plan = ScanPlan(
        **{"rows": 4, "cols": 6, "block": (2, 2), "exposures": (0.002, 0.02), "dark_frames": 1, **plan_fields}
    )
    layout = Layout(
        exposures=len(plan.exposures),
        rows=plan.rows,
        cols=plan.cols,
        height=64,
        width=64,
        channels=3,
        block=plan.block,
        dark_frames=plan.dark_frames,
        exposure_times=plan.exposures,
        dtype="uint16",
        bracket=plan.bracket,
    )
    c = plan.commands()
    dataset = Dataset.create(
        tmp_path / name,
        layout,
        plan=plan.to_dict(),
        instrument=instrument.describe(),
        calibration=calibration.to_dict(),
        rays=calibration.rays(c[..., 0], c[..., 1]),
    )
    instrument.connect()
    return instrument, plan, dataset, calibration


def _pause_listener(also=None):
    """(paused event, pause messages, listener): the listener records each pause (its message, and its
    typed reason in ``listen.reasons``), after ``also(event)``."""
    paused = threading.Event()
    messages: list[str] = []
    reasons: list[Reason] = []

    def listen(event: RunEvent) -> None:
        if also is not None:
            also(event)
        if event.state is RunState.PAUSED:
            messages.append(event.message)
            reasons.append(event.reason)
            paused.set()

    listen.reasons = reasons  # type: ignore[attr-defined]
    return paused, messages, listen


def _run(instrument, plan, dataset, calibration, listener=None) -> ScanRunner:
    runner = ScanRunner(instrument, plan, dataset, calibration, listener=listener)
    runner.start()
    runner.wait(60)
    return runner


@pytest.mark.parametrize("bracket", ["pass", "point"])
def test_a_small_scan_runs_to_completion(tmp_path: Path, bracket: str) -> None:
    instrument, plan, dataset, calibration = _setup(tmp_path, bracket=bracket)
    events: list[RunEvent] = []
    runner = _run(instrument, plan, dataset, calibration, events.append)
    assert runner.state is RunState.DONE and runner.error is None
    assert dataset.is_complete()
    reopened = Dataset.open(dataset.path)
    np.testing.assert_array_equal(reopened.telemetry("command")[0], plan.commands())
    assert np.all(reopened.telemetry("attempts")[:] == 1)
    assert reopened.frames[:].max() > 0 and reopened.dark is not None
    frames = [e for e in events if e.frame is not None]
    assert len(frames) == 4 * 6 * 2
    assert frames[-1].points_done == frames[-1].points_total == 48
    # The monitors' frame is the stored one.
    last = frames[-1]
    e, i, j = last.pixel
    np.testing.assert_array_equal(reopened.frames[e, i, j], last.frame.image)
    events_in_journal = [entry["event"] for entry in reopened.journal.read()]
    assert events_in_journal[0] == "start" and events_in_journal[-1] == "done"
    instrument.close()


def _reference(tmp_path: Path, **plan_fields: Any) -> np.ndarray:
    """The raw frames of an uninterrupted scan with the same seed."""
    instrument, plan, dataset, calibration = _setup(tmp_path, "reference", **plan_fields)
    assert _run(instrument, plan, dataset, calibration).state is RunState.DONE
    instrument.close()
    return dataset.frames[:]


def test_pause_waits_between_points_and_resume_finishes(tmp_path: Path) -> None:
    instrument, plan, dataset, calibration = _setup(tmp_path, bracket="point")
    paused = threading.Event()
    seen: list[RunEvent] = []

    def listen(event: RunEvent) -> None:
        seen.append(event)
        if event.frame is not None and event.points_done == 9:
            runner.pause()
        if event.state is RunState.PAUSED:
            paused.set()

    runner = ScanRunner(instrument, plan, dataset, calibration, listener=listen)
    runner.start()
    assert paused.wait(30)
    assert runner.state is RunState.PAUSED and runner.reason is Reason.PAUSED_BY_USER
    done_at_pause = max(e.points_done for e in seen)
    assert done_at_pause == 10  # the bracket of the 5th point (2 exposures) was finished first
    assert not instrument.laser.enabled  # no beam while paused
    runner.resume()
    assert runner.wait(60) is RunState.DONE
    np.testing.assert_array_equal(dataset.frames[:], _reference(tmp_path, bracket="point"))
    instrument.close()


def test_abort_keeps_what_was_written_and_resume_gives_identical_raw_data(tmp_path: Path) -> None:
    reference = _reference(tmp_path)
    instrument, plan, dataset, calibration = _setup(tmp_path)

    def listen(event: RunEvent) -> None:
        if event.frame is not None and event.points_done == 17:
            runner.abort()

    runner = ScanRunner(instrument, plan, dataset, calibration, listener=listen)
    runner.start()
    assert runner.wait(60) is RunState.IDLE and runner.reason is Reason.ABORTED
    done = dataset.done_blocks()
    assert 0 < len(done) < 12
    instrument.close()
    # A new process: a fresh instrument with the same seed, the dataset reopened.
    instrument, _, _, _ = _setup(tmp_path, "unused")
    reopened = Dataset.open(dataset.path, writable=True)
    assert _run(instrument, plan, reopened, calibration).state is RunState.DONE
    np.testing.assert_array_equal(reopened.frames[:], reference)
    instrument.close()


def test_camera_timeouts_are_retried(tmp_path: Path) -> None:
    instrument, plan, dataset, calibration = _setup(tmp_path, camera={"dropped_frame_rate": 0.2}, retries=10)
    runner = _run(instrument, plan, dataset, calibration)
    assert runner.state is RunState.DONE
    attempts = dataset.telemetry("attempts")[:]
    assert attempts.max() > 1 and attempts.min() == 1


def test_a_disconnect_pauses_with_the_error_and_resume_finishes(tmp_path: Path, monkeypatch) -> None:
    instrument, plan, dataset, calibration = _setup(tmp_path)
    camera = instrument.camera
    original = camera.grab
    calls = {"n": 0}

    def flaky(**kwargs: Any):
        calls["n"] += 1
        if calls["n"] == 7:
            camera.close()
            raise DeviceDisconnected(camera.name, "grab", "cable pulled")
        return original(**kwargs)

    monkeypatch.setattr(camera, "grab", flaky)
    paused, messages, listen = _pause_listener()
    runner = ScanRunner(instrument, plan, dataset, calibration, listener=listen)
    runner.start()
    assert paused.wait(30)
    assert "virtual camera: grab: cable pulled" in messages[0]
    assert listen.reasons == [Reason.DEVICE_FAULT]
    runner.resume()  # the runner reconnects devices that report not connected
    assert runner.wait(60) is RunState.DONE
    assert dataset.is_complete()


def test_a_laser_that_goes_off_mid_block_pauses_and_the_block_is_taken_again(tmp_path: Path) -> None:
    reference = _reference(tmp_path)
    instrument, plan, dataset, calibration = _setup(tmp_path)
    rig = instrument.laser.rig
    frames = {"n": 0}

    def open_sphere(event: RunEvent) -> None:
        if event.frame is not None:
            frames["n"] += 1
            if frames["n"] == 6:  # inside the second block: the sphere is opened, the interlock cuts the beam
                rig.set_interlock(False)

    paused, messages, listen = _pause_listener(open_sphere)
    runner = ScanRunner(instrument, plan, dataset, calibration, listener=listen)
    runner.start()
    assert paused.wait(30)
    assert "laser went off during the block" in messages[0]
    assert listen.reasons == [Reason.DEVICE_FAULT]
    assert len(dataset.done_blocks()) == 1  # the first block only: nothing dark was written
    rig.set_interlock(True)
    runner.resume()
    assert runner.wait(60) is RunState.DONE
    # every frame is lit: the raw data equal those of a scan that was never interrupted
    np.testing.assert_array_equal(Dataset.open(dataset.path).frames[:], reference)


def test_a_failed_write_pauses_and_loses_nothing(tmp_path: Path, monkeypatch) -> None:
    reference = _reference(tmp_path)
    instrument, plan, dataset, calibration = _setup(tmp_path)
    original = dataset.store  # the write-behind writer's first step, in its own thread
    calls = {"n": 0}

    def failing(staged: StagedWrite) -> None:
        calls["n"] += staged.event == "block"  # the dark frames' writes not counted
        if calls["n"] == 3 and staged.event == "block":
            raise DatasetWriteError(f"{dataset.path}: no space left on device")
        original(staged)

    monkeypatch.setattr(dataset, "store", failing)
    paused = threading.Event()

    def listen(event: RunEvent) -> None:
        if event.state is RunState.PAUSED:
            assert event.reason is Reason.WRITE_FAILURE and "no space left on device" in event.message
            paused.set()

    runner = ScanRunner(instrument, plan, dataset, calibration, listener=listen)
    runner.start()
    assert paused.wait(30)
    assert len(dataset.done_blocks()) == 2
    runner.resume()
    assert runner.wait(60) is RunState.DONE
    np.testing.assert_array_equal(dataset.frames[:], reference)


def test_hardware_timed_scan_reacquires_lost_frames(tmp_path: Path) -> None:
    instrument, plan, dataset, calibration = _setup(
        tmp_path, camera={"dropped_frame_rate": 0.2}, trigger="hardware", exposures=(0.002,)
    )
    runner = _run(instrument, plan, dataset, calibration)
    assert runner.state is RunState.DONE
    attempts = dataset.telemetry("attempts")[:]
    assert attempts.max() >= 2  # some frames were lost in the waveform and taken again
    np.testing.assert_array_equal(dataset.telemetry("command")[0], plan.commands())
    instrument.close()
