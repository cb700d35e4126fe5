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
    rig = instrument.camera.rig
    start = rig.clock
    instrument.galvo.move(20000, -10000)
    instrument.galvo.wait_settled()
    expected = 20000 / config.galvo.slew_rate + config.galvo.settle_s
    # The travel ends at the reached position: the target plus jitter (5 sigma of it allowed).
    assert rig.clock - start == pytest.approx(
        expected, abs=5 * config.galvo.jitter_units / config.galvo.slew_rate
    )
    x, y = instrument.galvo.position()
    assert abs(x - 20000) <= 2 and abs(y + 10000) <= 2
    instrument.galvo.move(-20000, 0)
    with pytest.raises(DeviceTimeout, match="still moving"):
        instrument.galvo.wait_settled(timeout=1e-3)


def test_interlock_blocks_the_laser_and_opening_it_switches_the_beam_off(make_stage) -> None:
    instrument, _ = make_stage({"camera": SMALL_CAMERA, "scene": "empty"})
    rig = instrument.camera.rig
    instrument.laser.set_enabled(True)
    lit = instrument.camera.grab().image
    rig.set_interlock(False)
    assert not instrument.laser.enabled
    assert not instrument.laser.interlock_closed()
    with pytest.raises(CommandRefused, match="interlock is open"):
        instrument.laser.set_enabled(True)
    dark = instrument.camera.grab().image
    assert lit.astype(float).sum() > 2 * dark.astype(float).sum()
    rig.set_interlock(True)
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


def _play(instrument, points, dwell, exposure=1e-5):
    camera, galvo = instrument.camera, instrument.galvo
    instrument.laser.set_power(1e-4)
    instrument.laser.set_enabled(True)
    camera.set_exposure(exposure)  # the direct spot unclipped
    camera.set_trigger(TriggerMode.HARDWARE)
    galvo.arm_waveform(points, dwell=dwell)
    start = instrument.camera.rig.clock
    galvo.start_waveform()
    got = []
    while True:
        try:
            got.append(camera.grab(timeout=0.1))
        except DeviceTimeout:
            break
    galvo.wait_waveform(timeout=1.0)
    return start, got


POINTS12 = np.array([[-5000 + 1000 * k, 2000] for k in range(12)], dtype=np.int32)


def test_hardware_trigger_follows_the_waveform_and_shows_dropped_frames(make_stage) -> None:
    instrument, config = make_stage(
        {"camera": {**SMALL_CAMERA, "dropped_frame_rate": 0.25}, "scene": "empty"}
    )
    dwell = 0.006  # longer than the frame interval (5 ms): only drops lose frames
    start, got = _play(instrument, POINTS12, dwell)
    indices = [f.meta.index for f in got]
    assert 3 <= len(indices) <= 11 and len(set(indices)) == len(indices)  # binomial(12, 0.75): 9 expected
    g = config.galvo
    for frame in got:
        k = frame.meta.index
        assert frame.meta.trigger is TriggerMode.HARDWARE
        assert frame.meta.extra["galvo_command"] == POINTS12[k].tolist()
        # Each exposure starts at its pulse: after k dwells and k + 1 moves (the slowest axis, plus settling),
        # the first from (0, 0) to (-5000, 2000), then 1000 units each.
        travel = (5000 + 1000 * k) / g.slew_rate + (k + 1) * g.settle_s
        assert frame.meta.timestamp == pytest.approx(start + k * dwell + travel, abs=1e-6)
    # Each frame shows the spot where its point put it: the brightest pixel moves along the scan.
    spots = [np.unravel_index(np.argmax(f.image[..., 1]), f.image.shape[:2]) for f in got]
    assert len(set(spots)) == len(spots)


def test_triggers_while_the_sensor_is_busy_are_missed(make_stage) -> None:
    instrument, config = make_stage({"camera": SMALL_CAMERA, "scene": "empty"})
    # Pulses 2.5 ms apart against a 5 ms frame interval: the camera catches every other one.
    _, got = _play(instrument, POINTS12, 0.002)
    starts = [f.meta.timestamp for f in got]
    assert np.all(np.diff(starts) >= 1 / config.camera.max_fps - 1e-12)
    assert [f.meta.index for f in got] == list(range(0, 12, 2))
    # And an exposure longer than the pulse spacing misses more.
    _, slow = _play(instrument, POINTS12, 0.002, exposure=0.009)
    first = slow[0].meta.index  # trigger counts run on from the first waveform
    assert [f.meta.index - first for f in slow] == list(range(0, 12, 4))


def test_grab_honours_its_timeout(make_stage) -> None:
    instrument, _ = make_stage({"camera": SMALL_CAMERA})
    camera, rig = instrument.camera, instrument.camera.rig
    camera.set_exposure(1.5)
    before = rig.clock
    with pytest.raises(DeviceTimeout, match=r"would end after the 0\.01 s timeout"):
        camera.grab(timeout=0.01)
    assert rig.clock == pytest.approx(before + 0.01)
    camera.set_exposure(1e-3)
    camera.set_trigger(TriggerMode.HARDWARE)
    instrument.galvo.arm_waveform(np.array([[0, 0], [100, 0]], dtype=np.int32), dwell=5.0)
    instrument.galvo.start_waveform()
    first = camera.grab(timeout=0.1)
    with pytest.raises(DeviceTimeout, match=r"no trigger within 0\.1 s"):
        camera.grab(timeout=0.1)  # the next pulse is 5 s away
    assert camera.grab(timeout=6.0).meta.index == first.meta.index + 1  # it was kept for a later grab


def test_position_reads_back_the_mirrors_during_moves_and_waveforms(make_stage) -> None:
    instrument, config = make_stage({"camera": SMALL_CAMERA, "galvo": {"jitter_units": 0.0}})
    galvo, rig = instrument.galvo, instrument.camera.rig
    galvo.move(20000, 0)
    assert galvo.position() == (0, 0)  # the move has just started
    elapsed = 10000 / config.galvo.slew_rate
    rig.advance(elapsed)
    travel = 20000 / config.galvo.slew_rate + config.galvo.settle_s  # the model slews over the whole travel
    assert abs(galvo.position()[0] - 20000 * elapsed / travel) <= 1
    galvo.wait_settled()
    points = np.array([[-20000, 0], [0, 0], [20000, 0]], dtype=np.int32)
    galvo.arm_waveform(points, dwell=0.01)
    galvo.start_waveform()
    seen = []
    for _ in range(20):  # 80 ms: 20.3 ms to the first point, then 10 ms dwells and 10.3 ms moves
        rig.advance(0.004)
        seen.append(galvo.position()[0])
    assert seen[0] == 20000 and -20000 in seen and 0 in seen and seen[-1] == 20000


def test_bad_values_are_device_errors_not_type_errors(make_stage) -> None:
    instrument, _ = make_stage({"camera": SMALL_CAMERA})
    with pytest.raises(OutOfLimits, match=r"virtual laser: .*power must be a number"):
        instrument.laser.set_power("high")  # type: ignore[arg-type]
    with pytest.raises(OutOfLimits, match=r"virtual camera: .*exposure must be a number"):
        instrument.camera.set_exposure(None)  # type: ignore[arg-type]
    with pytest.raises(OutOfLimits, match=r"virtual galvo: .*x must be a number"):
        instrument.galvo.move(None, 0)  # type: ignore[arg-type]
    with pytest.raises(CommandRefused, match="unknown mode 'hw'"):
        instrument.camera.set_trigger("hw")  # type: ignore[arg-type]
    with pytest.raises(CommandRefused, match="dwell must be in"):
        instrument.galvo.arm_waveform(np.zeros((2, 2), dtype=np.int32), dwell=float("inf"))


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
    instrument.camera.set_trigger(TriggerMode.HARDWARE)  # arming the camera forgets earlier pulses
    with pytest.raises(DeviceTimeout, match="no trigger within"):
        instrument.camera.grab(timeout=0.01)
