"""What a serial line does wrong, injected by the emulator: damaged, noisy, split, late and lost replies."""

import time

import pytest

from dualstage.instrument.errors import DeviceTimeout
from dualstage.plugins.serial_controller.galvo import SerialGalvo
from dualstage.plugins.serial_controller.protocol import ErrorCode


def test_malformed_reply_is_discarded_and_the_command_resent(galvo, emulator):
    galvo.move(300, 400)
    galvo.wait_settled()
    emulator.corrupt_next_reply(verb="POS")
    assert galvo.position() == (300, 400)
    first, second = emulator.commands("POS")[-2:]
    assert first == second  # the same line, sequence number included


def test_a_resent_command_is_not_executed_twice(galvo, controller, emulator):
    emulator.corrupt_next_reply(verb="TRG")
    assert galvo.trigger() == 1
    assert len(emulator.commands("TRG")) == 2
    assert controller.triggers == 1  # one pulse: the controller repeated its reply, not the trigger


def test_noise_before_a_reply_is_discarded(galvo, emulator):
    emulator.garbage_before_next_reply(b"\x00\xff\x13#~ line noise\n", verb="POS")
    assert galvo.position() == (0, 0)
    emulator.garbage_before_next_reply(b"\xfe\xfe", verb="POS")  # no newline: it spoils the reply itself
    assert galvo.position() == (0, 0)


def test_unasked_noise_between_commands_is_ignored(galvo, emulator):
    emulator.send_garbage(b"~~~ \x00 noise without an end " * 10)
    emulator.send_garbage(b"\n12 OK*00\n")
    time.sleep(0.02)
    galvo.move(7, 7)
    galvo.wait_settled()
    assert galvo.position() == (7, 7)


def test_two_malformed_replies_time_out(galvo, emulator):
    emulator.corrupt_next_reply(verb="POS")
    emulator.corrupt_next_reply(verb="POS")
    with pytest.raises(
        DeviceTimeout, match=r"read position: no valid reply .* \(2 malformed replies discarded\)"
    ):
        galvo.position(timeout=0.15)
    assert galvo.position() == (0, 0)


def test_command_damaged_on_the_way_is_sent_again(galvo, emulator, controller):
    emulator.refuse_next("MOV", ErrorCode.BAD_CHECKSUM, "bad checksum")
    galvo.move(50, 60)
    galvo.wait_settled()
    assert controller.position() == (50, 60)


def test_reply_split_across_slow_writes_is_assembled(galvo, emulator):
    galvo.move(-1234, 5678)
    galvo.wait_settled()
    emulator.split_next_reply(pieces=4, delay=0.03, verb="POS")
    start = time.monotonic()
    assert galvo.position() == (-1234, 5678)
    assert time.monotonic() - start >= 0.09


def test_late_reply_times_out_and_is_discarded_later(galvo, emulator):
    galvo.move(100, 100)
    galvo.wait_settled()
    emulator.delay_next_reply(0.25, verb="POS")
    start = time.monotonic()
    with pytest.raises(
        DeviceTimeout, match=r"serial galvo on .*: read position: no valid reply within 0\.1 s"
    ):
        galvo.position(timeout=0.1)
    assert 0.1 <= time.monotonic() - start < 0.4
    time.sleep(0.2)  # the late (100, 100) reply is waiting in the port now
    galvo.move(200, -200)
    galvo.wait_settled()
    assert galvo.position() == (200, -200)


def test_late_reply_arriving_during_the_next_command_is_discarded(galvo, emulator):
    galvo.move(100, 100)
    galvo.wait_settled()
    emulator.delay_next_reply(0.15, verb="POS")  # holds back the next reply too, as a busy controller would
    with pytest.raises(DeviceTimeout):
        galvo.position(timeout=0.05)
    assert galvo.status().state.value == "IDLE"  # its reply follows the stale POS reply


def test_dropped_reply_times_out_and_the_next_command_works(galvo, emulator):
    emulator.drop_next_reply(verb="POS")
    start = time.monotonic()
    with pytest.raises(DeviceTimeout, match=r"read position: no valid reply within 0\.2 s"):
        galvo.position(timeout=0.2)
    assert time.monotonic() - start >= 0.2
    assert galvo.position() == (0, 0)


def test_the_device_timeout_applies_when_a_call_gives_none(emulator):
    galvo = SerialGalvo(emulator.port, timeout=0.12)
    galvo.connect()
    try:
        emulator.drop_next_reply()
        start = time.monotonic()
        with pytest.raises(DeviceTimeout, match=r"within 0\.12 s"):
            galvo.position()
        assert 0.12 <= time.monotonic() - start < 0.5
    finally:
        galvo.close()
