"""The virtual devices behave as the Protocols promise: errors, limits, timing, triggers, interlock."""

from __future__ import annotations

import numpy as np
import pytest

from dualstage.instrument.devices import Camera, Galvo, Laser, TriggerMode
from dualstage.instrument.errors import CommandRefused, DeviceDisconnected, DeviceTimeout, OutOfLimits
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage

from .conftest import SMALL_CAMERA


def test_devices_satisfy_the_protocols_and_describe_themselves(make_stage) -> None:
    instrument, config = make_stage({"camera": SMALL_CAMERA})
    assert isinstance(instrument.galvo, Galvo)
    assert isinstance(instrument.camera, Camera)
    assert isinstance(instrument.laser, Laser)
    description = instrument.describe()
    assert description["virtual_stage"]["scene"] == config.scene
    assert description["scene"]["objects"][0]["material"]["kind"] == "glossy"
    assert description["camera"]["shape"] == [160, 160, 3]
    assert description["true_calibration"]["radius"] == 77.0


def test_calls_before_connect_fail_with_the_device_name() -> None:
    instrument = build_virtual_stage(stage_config({"camera": SMALL_CAMERA}))
    with pytest.raises(DeviceDisconnected, match="virtual galvo: move to"):
        instrument.galvo.move(0, 0)
    with pytest.raises(DeviceDisconnected, match="virtual camera: grab: not connected"):
        instrument.camera.grab()
    with pytest.raises(DeviceDisconnected, match="virtual laser"):
        instrument.laser.set_enabled(True)


def test_limits_are_checked_before_anything_moves(make_stage) -> None:
    instrument, _ = make_stage({"camera": SMALL_CAMERA})
    with pytest.raises(OutOfLimits, match=r"x outside \[-30000, 30000\]"):
        instrument.galvo.move(30001, 0)
    with pytest.raises(OutOfLimits, match="y must be a whole command unit"):
        instrument.galvo.move(0, 1.5)  # type: ignore[arg-type]
    assert instrument.galvo.position() == (0, 0)
    with pytest.raises(OutOfLimits, match="exposure must be in"):
        instrument.camera.set_exposure(5.0)
    with pytest.raises(OutOfLimits, match="gain must be in"):
        instrument.camera.set_gain(0.5)
    with pytest.raises(OutOfLimits, match=r"power must be in \[0, 0.02\] W"):
        instrument.laser.set_power(0.5)


def test_moves_take_slew_and_settle_time_and_reach_within_the_jitter(make_stage) -> None:
    instrument, config = make_stage({"camera": SMALL_CAMERA})
    bench = instrument.camera.bench
    start = bench.clock
    instrument.galvo.move(20000, -10000)
    instrument.galvo.wait_settled()
    expected = 20000 / config.galvo.slew_rate + config.galvo.settle_s
    # The travel ends at the reached position: the target plus jitter (5 sigma of it allowed).
    assert bench.clock - start == pytest.approx(
        expected, abs=5 * config.galvo.jitter_units / config.galvo.slew_rate
    )
    x, y = instrument.galvo.position()
    assert abs(x - 20000) <= 2 and abs(y + 10000) <= 2
    instrument.galvo.move(-20000, 0)
    with pytest.raises(DeviceTimeout, match="still moving"):
        instrument.galvo.wait_settled(timeout=1e-3)


def test_interlock_blocks_the_laser_and_opening_it_switches_the_beam_off(make_stage) -> None:
    instrument, _ = make_stage({"camera": SMALL_CAMERA, "scene": "empty"})
    bench = instrument.camera.bench
    instrument.laser.set_enabled(True)
    lit = instrument.camera.grab().image
    bench.set_interlock(False)
    assert not instrument.laser.enabled
    assert not instrument.laser.interlock_closed()
    with pytest.raises(CommandRefused, match="interlock is open"):
        instrument.laser.set_enabled(True)
    dark = instrument.camera.grab().image
    assert lit.astype(float).sum() > 2 * dark.astype(float).sum()
    bench.set_interlock(True)
    instrument.laser.set_enabled(True)
    instrument.close()
    assert not instrument.laser.enabled  # closing never leaves the beam on


def test_frame_rate_limit_and_metadata(make_stage) -> None:
    instrument, config = make_stage({"camera": SMALL_CAMERA})
    instrument.camera.set_exposure(1e-4)
    frames = [instrument.camera.grab() for _ in range(3)]
    starts = [f.meta.timestamp for f in frames]
    assert np.diff(starts) == pytest.approx(1 / config.camera.max_fps)
    meta = frames[0].meta
    assert [f.meta.index for f in frames] == [0, 1, 2]
    assert (meta.exposure, meta.gain, meta.trigger) == (1e-4, 1.0, TriggerMode.SOFTWARE)
    assert frames[0].image.shape == (160, 160, 3) and frames[0].image.dtype == np.uint16


def test_dropped_frames_time_out_in_software_mode(make_stage) -> None:
    instrument, _ = make_stage({"camera": {**SMALL_CAMERA, "dropped_frame_rate": 0.3}})
    outcomes = []
    for k in range(40):
        instrument.galvo.move(100 * k, 0)
        try:
            instrument.camera.grab(timeout=0.5)
            outcomes.append("")
        except DeviceTimeout as exc:
            outcomes.append(str(exc))
    lost = [message for message in outcomes if message]
    assert all("virtual camera: grab: no frame within 0.5 s" in message for message in lost)
    outcomes = [not message for message in outcomes]
    assert 3 <= outcomes.count(False) <= 25  # binomial(40, 0.3): 12 expected


def test_hardware_trigger_follows_the_waveform_and_shows_dropped_frames(make_stage) -> None:
    instrument, _ = make_stage({"camera": {**SMALL_CAMERA, "dropped_frame_rate": 0.25}, "scene": "empty"})
    camera, galvo = instrument.camera, instrument.galvo
    instrument.laser.set_power(1e-4)
    instrument.laser.set_enabled(True)
    camera.set_exposure(1e-5)  # the direct spot unclipped
    camera.set_trigger(TriggerMode.HARDWARE)
    points = np.array([[-5000 + 1000 * k, 2000] for k in range(12)], dtype=np.int32)
    galvo.arm_waveform(points, dwell=0.002)
    galvo.start_waveform()
    got = []
    while True:
        try:
            got.append(camera.grab(timeout=0.1))
        except DeviceTimeout:
            break
    galvo.wait_waveform(timeout=1.0)
    indices = [f.meta.index for f in got]
    assert indices == sorted(indices) and len(indices) < 12  # some dropped: the gaps show which
    for frame in got:
        assert frame.meta.trigger is TriggerMode.HARDWARE
        assert frame.meta.extra["galvo_command"] == points[frame.meta.index].tolist()
    # Each frame shows the spot where its point put it: the brightest pixel moves along the scan.
    spots = [np.unravel_index(np.argmax(f.image[..., 1]), f.image.shape[:2]) for f in got]
    assert len(set(spots)) == len(spots)


def test_waveform_is_checked(make_stage) -> None:
    instrument, _ = make_stage({"camera": SMALL_CAMERA})
    galvo = instrument.galvo
    with pytest.raises(OutOfLimits, match=r"point 1 \(40000, 0\)"):
        galvo.arm_waveform(np.array([[0, 0], [40000, 0]], dtype=np.int32), dwell=0.001)
    with pytest.raises(CommandRefused, match="shape"):
        galvo.arm_waveform(np.zeros((3,), dtype=np.int32), dwell=0.001)
    with pytest.raises(CommandRefused, match="dwell"):
        galvo.arm_waveform(np.zeros((2, 2), dtype=np.int32), dwell=0.0)
    with pytest.raises(CommandRefused, match="no waveform armed"):
        galvo.start_waveform()
    galvo.arm_waveform(np.zeros((200, 2), dtype=np.int32), dwell=0.01)
    galvo.start_waveform()
    with pytest.raises(DeviceTimeout, match="still playing"):
        galvo.wait_waveform(timeout=0.5)
    instrument.camera.set_trigger(TriggerMode.HARDWARE)
    with pytest.raises(DeviceTimeout, match="no trigger within"):
        instrument.camera.grab(timeout=0.01)
