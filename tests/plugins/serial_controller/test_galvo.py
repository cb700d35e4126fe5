"""SerialGalvo against the emulated controller over a real pty: identify, moves, limits, errors, waveforms."""

import os
import time

import numpy as np
import pytest
import serial

from dualstage.instrument.devices import Galvo
from dualstage.instrument.errors import CommandRefused, DeviceDisconnected, DeviceTimeout, OutOfLimits
from dualstage.instrument.limits import GalvoLimits
from dualstage.plugins.serial_controller import ControllerRefused
from dualstage.plugins.serial_controller.controller_model import ControllerSpec, EmulatedController
from dualstage.plugins.serial_controller.galvo import SerialGalvo
from dualstage.plugins.serial_controller.laser import SerialLaser
from dualstage.plugins.serial_controller.protocol import ControllerState, ErrorCode
from dualstage.plugins.serial_controller.pty_emulator import ControllerEmulator

TIMEOUT = 0.3  # seconds; a pty round trip takes well under a millisecond


def test_identify_and_describe(galvo, emulator):
    assert isinstance(galvo, Galvo)
    assert galvo.connected
    assert galvo.supports_waveform
    assert galvo.name == f"serial galvo on {emulator.port}"
    info = galvo.describe()
    assert info["model"] == "DSG-2"
    assert info["firmware"] == "1.4.0"
    assert info["serial_number"] == "EMU00001"
    assert info["port"] == emulator.port
    assert info["baudrate"] == 115200
    assert info["limits"] == {"x_min": -32768, "x_max": 32767, "y_min": -32768, "y_max": 32767}
    assert info["waveform"] == {"max_points": 4096, "min_dwell": 50e-6, "max_dwell": 10.0}


def test_opens_the_pty_device_itself(controller):
    with ControllerEmulator(controller) as emu:
        assert emu.port.startswith("/dev/")
        galvo = SerialGalvo(emu.port, timeout=TIMEOUT)
        galvo.connect()
        try:
            assert galvo.position() == (0, 0)
        finally:
            galvo.close()


def test_move_settle_and_read_back(galvo, controller):
    galvo.move(12000, -3400)
    galvo.wait_settled()
    assert galvo.position() == (12000, -3400)
    assert controller.position() == (12000, -3400)
    assert galvo.status().state is ControllerState.IDLE
    galvo.move(np.int32(5), np.int64(-5))  # numpy integers are whole command units
    galvo.wait_settled()
    assert galvo.position() == (5, -5)


def test_wait_settled_times_out_on_slow_mirrors(tmp_path):
    slow = EmulatedController(ControllerSpec(slew_rate=1e4))  # 65 ms per 650 units
    with ControllerEmulator(slow) as emu:
        galvo = SerialGalvo(emu.port, timeout=TIMEOUT)
        galvo.connect()
        try:
            galvo.move(30000, 0)
            with pytest.raises(DeviceTimeout, match=r"serial galvo on .*: wait for the mirrors to settle"):
                galvo.wait_settled(timeout=0.05)
            x, _ = galvo.position()
            assert 0 < x < 30000
        finally:
            galvo.close()


def test_out_of_limits_is_refused_before_sending(emulator):
    galvo = SerialGalvo(emulator.port, timeout=TIMEOUT, limits=GalvoLimits(x_min=-1000, x_max=1000))
    galvo.connect()
    try:
        with pytest.raises(OutOfLimits, match=r"move to \(2000, 0\): x outside \[-1000, 1000\]"):
            galvo.move(2000, 0)
        with pytest.raises(OutOfLimits, match="whole command unit"):
            galvo.move(1.5, 0)
        with pytest.raises(OutOfLimits):
            galvo.move(0, 40000)
        assert emulator.commands("MOV") == []
    finally:
        galvo.close()


def test_error_reply_is_command_refused_with_the_code(galvo, emulator):
    emulator.refuse_next("MOV", ErrorCode.BUSY, "mirrors overheated")
    with pytest.raises(CommandRefused, match=r"move to \(10, 10\): controller error 6 \(busy\)") as info:
        galvo.move(10, 10)
    assert isinstance(info.value, ControllerRefused)
    assert info.value.code == ErrorCode.BUSY
    assert info.value.text == "mirrors overheated"
    galvo.move(10, 10)  # the next one goes through
    galvo.wait_settled()
    assert galvo.position() == (10, 10)


def test_calls_without_a_connection_are_disconnected(emulator):
    galvo = SerialGalvo(emulator.port)
    with pytest.raises(DeviceDisconnected, match="not connected"):
        galvo.position()
    galvo.close()  # never connected: fine
    galvo.connect()
    galvo.close()
    galvo.close()  # twice: fine
    assert not galvo.connected
    with pytest.raises(DeviceDisconnected):
        galvo.move(0, 0)


def test_a_missing_port_is_disconnected(tmp_path):
    galvo = SerialGalvo(str(tmp_path / "ttyNOTHING"), timeout=TIMEOUT)
    with pytest.raises(DeviceDisconnected, match=r"connect: cannot open .*ttyNOTHING"):
        galvo.connect()
    assert not galvo.connected
    galvo.close()


def test_silent_port_times_out_at_connect(tmp_path):
    with ControllerEmulator(EmulatedController()) as emu:
        emu.drop_next_reply()
        galvo = SerialGalvo(emu.port, timeout=0.1)
        with pytest.raises(DeviceTimeout, match=r"connect: no valid reply within 0\.1 s"):
            galvo.connect()
        galvo.close()


def test_galvo_and_laser_share_one_connection(emulator, controller):
    galvo = SerialGalvo(emulator.port, timeout=TIMEOUT)
    laser = SerialLaser(emulator.port, timeout=TIMEOUT)
    galvo.connect()
    laser.connect()
    try:
        assert len(emulator.commands("IDN")) == 1  # the laser found the port open
        galvo.close()
        laser.set_power(0.1)  # still open for the laser
        assert controller.power == pytest.approx(0.1)
    finally:
        laser.close()
        galvo.close()


def test_two_names_of_one_port_share_the_connection(emulator, controller):
    galvo = SerialGalvo(emulator.port, timeout=TIMEOUT)  # the stable link
    laser = SerialLaser(os.path.realpath(emulator.port), timeout=TIMEOUT)  # the pty it points to
    galvo.connect()
    laser.connect()
    try:
        assert len(emulator.commands("IDN")) == 1
        galvo.move(1, 2)
        laser.set_power(0.05)
        galvo.wait_settled()
        assert controller.position() == (1, 2)
    finally:
        laser.close()
        galvo.close()


def test_another_process_cannot_drive_the_open_port(galvo, emulator):
    with pytest.raises(serial.SerialException, match="exclusively lock"):
        serial.Serial(emulator.port, exclusive=True)
    assert galvo.position() == (0, 0)


def test_a_port_locked_by_another_process_is_disconnected(emulator):
    other = serial.Serial(emulator.port, exclusive=True)
    try:
        galvo = SerialGalvo(emulator.port, timeout=TIMEOUT)
        with pytest.raises(DeviceDisconnected, match="cannot open"):
            galvo.connect()
        galvo.close()
    finally:
        other.close()


def test_one_port_one_baudrate(emulator):
    galvo = SerialGalvo(emulator.port, baudrate=115200)
    laser = SerialLaser(emulator.port, baudrate=9600)
    galvo.connect()
    try:
        with pytest.raises(ValueError, match="same baudrate"):
            laser.connect()
    finally:
        galvo.close()


def _grid(count):
    return np.array([[100 * i, -50 * i] for i in range(count)], dtype=np.int32)


def test_waveform_plays_with_a_trigger_per_point(galvo, emulator, controller):
    points = _grid(20)  # 3 PTS lines
    galvo.arm_waveform(points, dwell=0.002, trigger=True)
    assert len(emulator.commands("PTS")) == 3
    assert galvo.status().state is ControllerState.ARMED
    start = time.monotonic()
    galvo.start_waveform()
    galvo.wait_waveform(timeout=1.0)
    assert time.monotonic() - start >= 20 * 0.002  # played in real time
    assert controller.triggers == 20
    assert galvo.status().triggers == 20
    assert galvo.position() == (1900, -950)
    galvo.arm_waveform(points[:5], dwell=0.001, trigger=False)
    galvo.start_waveform()
    galvo.wait_waveform(timeout=1.0)
    assert controller.triggers == 20
    assert galvo.trigger() == 21


def test_waveform_wait_times_out_then_finishes(galvo):
    galvo.arm_waveform(_grid(10), dwell=0.02)
    galvo.start_waveform()
    with pytest.raises(
        DeviceTimeout, match=r"wait for the waveform: not finished within 0\.03 s \(point \d+ of 10\)"
    ):
        galvo.wait_waveform(timeout=0.03)
    with pytest.raises(ControllerRefused, match="busy"):
        galvo.move(0, 0)
    galvo.wait_waveform(timeout=1.0)


def test_waveform_arguments_are_checked_before_sending(emulator):
    small = SerialGalvo(emulator.port, timeout=TIMEOUT, limits=GalvoLimits(y_min=-100, y_max=100))
    small.connect()
    try:
        with pytest.raises(OutOfLimits, match=r"arm waveform \(3 points\): point 2: y outside"):
            small.arm_waveform(np.array([[0, 0], [0, 100], [0, 101]]), dwell=0.001)
        with pytest.raises(OutOfLimits, match=r"point 1: x must be a whole command unit"):
            small.arm_waveform(np.array([[0.0, 0.0], [0.5, 0.0]]), dwell=0.001)
        with pytest.raises(OutOfLimits, match="dwell"):
            small.arm_waveform(np.zeros((2, 2), np.int32), dwell=1e-6)
        with pytest.raises(OutOfLimits, match="at most 4096 points"):
            small.arm_waveform(np.zeros((4097, 2), np.int32), dwell=0.001)
        with pytest.raises(ValueError, match=r"shape \(N, 2\)"):
            small.arm_waveform(np.zeros((3, 3), np.int32), dwell=0.001)
        assert emulator.commands("WAV") == []
    finally:
        small.close()


def test_waveform_calls_out_of_order_are_refused(galvo):
    with pytest.raises(CommandRefused, match="no waveform is armed"):
        galvo.start_waveform()
    with pytest.raises(CommandRefused, match="no waveform was started"):
        galvo.wait_waveform(timeout=0.1)


def test_close_stops_a_running_waveform(emulator, controller):
    galvo = SerialGalvo(emulator.port, timeout=TIMEOUT)
    galvo.connect()
    galvo.arm_waveform(_grid(50), dwell=0.01)
    galvo.start_waveform()
    galvo.close()
    assert controller.state() is not ControllerState.RUNNING
    assert emulator.commands()[-1].verb == "STP"


@pytest.mark.parametrize("timeout", [float("nan"), float("inf"), -1.0])
def test_a_timeout_must_be_finite_seconds(galvo, timeout):
    with pytest.raises(ValueError, match="timeout must be a finite number of seconds"):
        galvo.position(timeout=timeout)
