"""A controller that resets (its boot line) or a cable pulled out: the driver recovers once, then gives up."""

import time

import numpy as np
import pytest

from dualstage.instrument.errors import DeviceDisconnected, DeviceTimeout
from dualstage.plugins.serial_controller import CommandInterrupted
from dualstage.plugins.serial_controller.protocol import ControllerState


def _verbs(emulator, since):
    return [(c.verb, *c.args) for c in emulator.commands()[since:]]


def test_reset_between_moves_restores_the_target_first(galvo, emulator, controller):
    galvo.move(1000, 2000)
    galvo.wait_settled()
    emulator.reset()
    time.sleep(0.02)  # the boot line is waiting in the port
    since = len(emulator.commands())
    galvo.move(3000, 4000)
    assert _verbs(emulator, since) == [("IDN",), ("MOV", "1000", "2000"), ("MOV", "3000", "4000")]
    galvo.wait_settled()
    assert galvo.position() == (3000, 4000)
    assert controller.boot_number == 2


def test_reset_instead_of_a_reply_retries_the_command_once(galvo, emulator, controller):
    galvo.move(-500, 700)
    galvo.wait_settled()
    emulator.reset_on_next_command()  # the next command is lost in the reset
    since = len(emulator.commands())
    galvo.wait_settled()
    assert _verbs(emulator, since) == [
        ("IDN",),
        ("MOV", "-500", "700"),
        ("POS",),
        *_verbs(emulator, since + 3),
    ]
    assert galvo.position() == (-500, 700)
    assert controller.position() == (-500, 700)


def test_reset_twice_in_a_row_is_disconnected(galvo, emulator):
    galvo.move(10, 10)
    emulator.reset_on_next_command(times=2)  # the command, then the identify of the recovery
    with pytest.raises(DeviceDisconnected, match=r"read position: the controller reset .*again"):
        galvo.position()
    # The next call restores the controller again (one recovery per call).
    galvo.wait_settled()
    assert galvo.position() == (10, 10)


def test_reset_of_a_command_that_must_not_repeat(galvo, emulator, controller):
    emulator.reset_on_next_command()
    with pytest.raises(CommandInterrupted, match="trigger: the controller reset before answering") as info:
        galvo.trigger()
    assert isinstance(info.value, DeviceTimeout)  # doing the step again is the remedy
    assert controller.triggers == 0
    assert galvo.trigger() == 1


def _line(count):
    return np.stack([np.arange(count) * 200, np.full(count, -300)], axis=1).astype(np.int32)


def test_reset_during_a_waveform(galvo, emulator, controller):
    galvo.move(111, 222)
    galvo.wait_settled()
    galvo.arm_waveform(_line(30), dwell=0.005)
    galvo.start_waveform()
    time.sleep(0.05)
    emulator.reset()
    with pytest.raises(CommandInterrupted, match="the controller reset during the waveform") as info:
        galvo.wait_waveform(timeout=1.0)
    assert "sent back to (111, 222)" in info.value.reason
    galvo.wait_settled()
    assert galvo.position() == (111, 222)
    # It is lost from the controller; starting it again loads it again.
    waves = len(emulator.commands("WAV"))
    galvo.start_waveform()
    assert len(emulator.commands("WAV")) == waves + 1
    galvo.wait_waveform(timeout=1.0)
    assert controller.triggers == 30  # counted from the reset
    assert galvo.position() == (29 * 200, -300)


def test_reset_between_arming_and_starting_loads_it_again(galvo, emulator, controller):
    galvo.arm_waveform(_line(12), dwell=0.001)
    emulator.reset()
    time.sleep(0.02)
    galvo.start_waveform()
    galvo.wait_waveform(timeout=1.0)
    assert controller.triggers == 12
    assert len(emulator.commands("WAV")) == 2


def test_reset_while_loading_a_waveform_loads_it_from_the_start(galvo, emulator, controller):
    emulator.reset_on_next_command()  # WAV is lost
    galvo.arm_waveform(_line(20), dwell=0.001)
    assert controller.state() is ControllerState.ARMED
    galvo.start_waveform()
    galvo.wait_waveform(timeout=1.0)
    assert controller.triggers == 20


def test_port_gone_is_disconnected(galvo, emulator):
    emulator.hang_up()
    with pytest.raises(
        DeviceDisconnected, match=r"read position: connection to .*ttyGALVO lost .* reopening it"
    ):
        galvo.position()
    assert not galvo.connected
    with pytest.raises(DeviceDisconnected):
        galvo.move(0, 0)
    galvo.close()
    galvo.close()


def test_replugged_cable_is_reopened_once(galvo, emulator, controller):
    galvo.move(400, 500)
    galvo.wait_settled()
    emulator.replug()
    since = len(emulator.commands())
    assert galvo.position() == (400, 500)
    assert _verbs(emulator, since) == [("IDN",), ("POS",)]  # same boot: nothing to restore


def test_controller_reset_while_unplugged_is_noticed_by_its_boot_number(galvo, emulator, controller):
    galvo.move(400, 500)
    galvo.wait_settled()
    emulator.replug()
    controller.reset()  # its boot line went nowhere
    since = len(emulator.commands())
    galvo.wait_settled()
    assert _verbs(emulator, since)[:3] == [("IDN",), ("IDN",), ("MOV", "400", "500")]
    assert galvo.position() == (400, 500)


def test_cable_back_after_a_failure_reconnects_on_the_next_call(galvo, emulator):
    emulator.hang_up()
    with pytest.raises(DeviceDisconnected):
        galvo.position()
    emulator.replug()
    assert galvo.position() == (0, 0)
    assert galvo.connected
