"""A camera that comes back after a disconnect with its settings lost: the scan pauses, and the resume takes
the block in progress again whole, so no frame of the wrong exposure is kept."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dualstage.instrument.dataset import Dataset
from dualstage.instrument.engine.states import Reason, RunState
from dualstage.instrument.errors import DeviceDisconnected
from dualstage.instrument.frame_audit import frame_audit
from dualstage.instrument.scan_runner import ScanRunner

from .test_scan_runner import _pause_listener, _reference, _setup


def test_a_camera_back_with_its_defaults_has_its_block_taken_again(tmp_path: Path, monkeypatch) -> None:
    reference = _reference(tmp_path)  # bracket "pass": the exposure is set once at each block's start
    instrument, plan, dataset, calibration = _setup(tmp_path)
    camera = instrument.camera
    grab, connect, calls = camera.grab, camera.connect, {"n": 0}

    def flaky_grab(**kwargs: Any):
        calls["n"] += 1
        if calls["n"] == 1 + 7:  # after exposure 0's dark frame: the 3rd frame of the 2nd block
            camera.close()
            raise DeviceDisconnected(camera.name, "grab", "cable pulled")
        return grab(**kwargs)

    def connect_with_defaults(**kwargs: Any) -> None:
        connect(**kwargs)
        camera.set_exposure(0.01)  # as a camera that powered up again: its own default exposure

    monkeypatch.setattr(camera, "grab", flaky_grab)
    monkeypatch.setattr(camera, "connect", connect_with_defaults)
    paused, messages, listen = _pause_listener()
    runner = ScanRunner(instrument, plan, dataset, calibration, listener=listen)
    runner.start()
    assert paused.wait(30)
    assert listen.reasons == [Reason.DEVICE_FAULT] and "cable pulled" in messages[0]
    runner.resume()  # the engine connects the camera again
    assert runner.wait(60) is RunState.DONE
    instrument.close()
    scanned = Dataset.open(dataset.path)
    np.testing.assert_array_equal(scanned.frames[:], reference)
    # The 2nd block's 4 frames, 2 taken before the camera went and 2 after it came back, were not kept.
    assert frame_audit(scanned).discarded == 4


def test_a_camera_back_with_its_defaults_during_the_dark_frames_has_them_taken_again(
    tmp_path: Path, monkeypatch
) -> None:
    """The dark frame grabbed again at once after the resume has the camera's default exposure: it is not
    kept; the stack is taken again at the plan's exposure. (The virtual camera's dark current is too small
    for the frames themselves to show it: the exposure each grab had is what is compared.)"""
    instrument, plan, dataset, calibration = _setup(tmp_path)
    camera = instrument.camera
    grab, connect = camera.grab, camera.connect
    grabs: list[tuple[float, np.ndarray]] = []

    def flaky_grab(**kwargs: Any):
        if not grabs:  # exposure 0's dark frame
            grabs.append((camera.exposure, np.empty(0)))
            camera.close()
            raise DeviceDisconnected(camera.name, "grab", "cable pulled")
        frame = grab(**kwargs)
        grabs.append((camera.exposure, frame.image))
        return frame

    def connect_with_defaults(**kwargs: Any) -> None:
        connect(**kwargs)
        camera.set_exposure(0.01)

    monkeypatch.setattr(camera, "grab", flaky_grab)
    monkeypatch.setattr(camera, "connect", connect_with_defaults)
    paused, _, listen = _pause_listener()
    runner = ScanRunner(instrument, plan, dataset, calibration, listener=listen)
    runner.start()
    assert paused.wait(30) and listen.reasons == [Reason.DEVICE_FAULT]
    runner.resume()
    assert runner.wait(60) is RunState.DONE
    instrument.close()
    assert [t for t, _ in grabs[:3]] == [0.002, 0.01, 0.002]  # failed; retried at the default; again
    scanned = Dataset.open(dataset.path)
    assert scanned.dark is not None
    np.testing.assert_array_equal(scanned.dark[0, 0], grabs[2][1])
