"""SerialLaser over a real pty: power, emission, interlock, limits, and what a controller reset does to it."""

import time

import pytest

from dualstage.instrument.devices import Laser
from dualstage.instrument.errors import CommandRefused, OutOfLimits
from dualstage.plugins.serial_controller import ControllerRefused
from dualstage.plugins.serial_controller.laser import SerialLaser
from dualstage.plugins.serial_controller.protocol import ErrorCode


def test_describe_and_limits_from_the_controller(laser, emulator):
    assert isinstance(laser, Laser)
    assert laser.name == f"serial laser on {emulator.port}"
    assert laser.limits.max_power == 0.5
    info = laser.describe()
    assert (info["model"], info["serial_number"], info["port"]) == ("DSG-2", "EMU00001", emulator.port)
    assert info["limits"] == {"max_power": 0.5}
    assert not laser.enabled
    assert laser.power == 0.0


def test_power_and_emission(laser, controller):
    assert laser.set_power(0.25) == pytest.approx(0.25)
    assert laser.power == pytest.approx(0.25)
    laser.set_enabled(True)
    assert laser.enabled
    assert controller.laser_on
    assert controller.power == pytest.approx(0.25)
    laser.set_enabled(False)
    assert not laser.enabled
    assert not controller.laser_on


def test_power_outside_the_limits_is_refused_before_sending(emulator):
    laser = SerialLaser(emulator.port, timeout=0.3, max_power=0.2)
    assert laser.limits.max_power == 0.2
    laser.connect()
    try:
        assert laser.limits.max_power == 0.2  # below the controller's 0.5 W
        for watts in (0.3, -0.1, float("nan")):
            with pytest.raises(OutOfLimits, match=r"power must be in \[0, 0\.2\] W"):
                laser.set_power(watts)
        assert emulator.commands("PWR") == []
    finally:
        laser.close()


def test_interlock_open_refuses_emission(laser, emulator):
    emulator.set_interlock(False)
    assert not laser.interlock_closed()
    with pytest.raises(
        CommandRefused, match=r"switch the laser on: controller error 5 \(interlock open\)"
    ) as info:
        laser.set_enabled(True)
    assert isinstance(info.value, ControllerRefused)
    assert info.value.code == ErrorCode.INTERLOCK_OPEN
    assert not laser.enabled
    emulator.set_interlock(True)
    assert laser.interlock_closed()
    laser.set_enabled(True)
    assert laser.enabled


def test_opening_the_interlock_cuts_emission(laser, emulator, controller):
    laser.set_power(0.1)
    laser.set_enabled(True)
    emulator.set_interlock(False)
    assert not controller.laser_on
    assert not laser.interlock_closed()
    assert not laser.enabled


def test_close_switches_the_laser_off(emulator, controller):
    laser = SerialLaser(emulator.port, timeout=0.3)
    laser.connect()
    laser.set_power(0.1)
    laser.set_enabled(True)
    laser.close()
    assert not controller.laser_on
    laser.close()


def test_connect_reads_the_laser_state(emulator, controller):
    first = SerialLaser(emulator.port, timeout=0.3)
    first.connect()
    first.set_power(0.3)
    first.close()
    again = SerialLaser(emulator.port, timeout=0.3)
    again.connect()
    try:
        assert again.power == pytest.approx(0.3)
        assert not again.enabled
    finally:
        again.close()


def test_a_reset_leaves_the_laser_off_and_the_next_call_says_so(galvo, laser, emulator, controller):
    laser.set_power(0.2)
    laser.set_enabled(True)
    emulator.reset()
    time.sleep(0.02)
    galvo.move(10, 20)  # the galvo's call notices the reset
    assert not laser.enabled
    assert laser.power == 0.0
    assert not controller.laser_on  # never switched back on behind the operator's back
    with pytest.raises(
        CommandRefused, match=r"the controller reset: the laser is off .* \(it was on at 0\.2 W\)"
    ):
        laser.set_enabled(True)
    assert not controller.laser_on
    laser.set_power(0.2)  # reported once; now it is the operator's call
    laser.set_enabled(True)
    assert controller.laser_on


def test_a_reset_noticed_by_a_laser_call_is_not_sent_on(laser, emulator, controller):
    laser.set_power(0.2)
    emulator.reset()
    time.sleep(0.02)
    with pytest.raises(CommandRefused, match="the controller reset"):
        laser.set_power(0.4)
    assert controller.power == 0.0
    assert laser.set_power(0.4) == pytest.approx(0.4)


def test_a_reset_in_reply_to_laser_on(laser, emulator, controller):
    emulator.reset_on_next_command()
    with pytest.raises(CommandRefused, match="the controller reset"):
        laser.set_enabled(True)
    assert not controller.laser_on
    assert not laser.enabled
