"""The emulated controller's behaviour on a hand-set clock: slewing, settling, waveform timing, triggers,
laser, interlock, errors and reset (no pty: ``handle_line`` directly)."""

import pytest

from dualstage.plugins.serial_controller.controller_model import ControllerSpec, EmulatedController
from dualstage.plugins.serial_controller.protocol import Command, ErrorReply, Reply, frame, parse_reply


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


@pytest.fixture
def clock():
    return Clock()


@pytest.fixture
def ctl(clock):
    # 1e6 units/s: a 20000-unit move takes 20 ms, then 0.5 ms to settle.
    return EmulatedController(ControllerSpec(slew_rate=1e6, settle_time=0.5e-3, max_power=0.5), clock=clock)


class Session:
    def __init__(self, ctl):
        self.ctl = ctl
        self.seq = 0

    def __call__(self, verb, *args):
        self.seq += 1
        reply = parse_reply(self.ctl.handle_line(Command(self.seq, verb, tuple(map(str, args))).encode()))
        assert reply.seq == self.seq
        return reply


@pytest.fixture
def cmd(ctl):
    return Session(ctl)


def _ok(reply):
    assert isinstance(reply, Reply), reply
    return reply.fields


def _err(reply):
    assert isinstance(reply, ErrorReply), reply
    return reply.code


def test_identify_and_capabilities(cmd):
    assert _ok(cmd("IDN")) == ("DSG-2", "1.4.0", "EMU00001", "1")
    assert _ok(cmd("CAP")) == ("0.5000", "4096", "50", "10000000")


def test_mirrors_slew_then_settle(cmd, clock):
    _ok(cmd("MOV", 20000, -10000))
    clock.now += 0.010  # half way on the longer axis
    assert _ok(cmd("POS")) == ("10000", "-5000", "0")
    assert _ok(cmd("STA"))[0] == "MOVING"
    clock.now += 0.010  # arrived, not yet settled
    assert _ok(cmd("POS")) == ("20000", "-10000", "0")
    clock.now += 0.0006
    assert _ok(cmd("POS")) == ("20000", "-10000", "1")
    assert _ok(cmd("STA"))[0] == "IDLE"


def test_a_new_move_starts_from_where_the_mirrors_are(cmd, clock):
    _ok(cmd("MOV", 20000, 0))
    clock.now += 0.005
    _ok(cmd("MOV", 0, 0))  # back from 5000
    clock.now += 0.0025
    assert _ok(cmd("POS"))[:2] == ("2500", "0")


@pytest.mark.parametrize(
    ("args", "code"),
    [(("32768", "0"), 4), (("0", "-32769"), 4), (("1.5", "0"), 3), (("0",), 3), (("a", "b"), 3)],
)
def test_move_arguments_are_checked(cmd, args, code):
    assert _err(cmd("MOV", *args)) == code
    assert _ok(cmd("STA"))[1] == str(code)  # last error, read and cleared
    assert _ok(cmd("STA"))[1] == "0"


def test_unknown_command_and_bad_checksum(ctl, cmd):
    assert _err(cmd("FLY")) == 2
    reply = parse_reply(ctl.handle_line(b"41 POS*00\n"))
    assert reply == ErrorReply(41, 1, "bad checksum")


def _load(cmd, points, dwell_us=1000, trigger=1):
    _ok(cmd("WAV", len(points), dwell_us, trigger))
    for start in range(0, len(points), 8):
        fields = _ok(cmd("PTS", *[v for p in points[start : start + 8] for v in p]))
    assert fields == (str(len(points)), str(len(points)))


def test_waveform_plays_in_real_time_with_a_trigger_per_point(ctl, cmd, clock):
    points = [(i * 100, -i * 100) for i in range(10)]
    _load(cmd, points)
    assert _ok(cmd("STA"))[0] == "ARMED"
    _ok(cmd("RUN"))
    clock.now += 0.0035  # in the dwell of point 3; triggers fire 0.5 ms into each dwell
    assert _ok(cmd("PRG")) == ("3", "10", "RUNNING")
    assert _ok(cmd("POS"))[:2] == ("300", "-300")
    assert ctl.triggers == 4
    assert _err(cmd("MOV", 0, 0)) == 6  # busy
    assert _err(cmd("TRG")) == 6
    clock.now += 0.0065
    assert _ok(cmd("PRG")) == ("10", "10", "DONE")
    assert _ok(cmd("POS")) == ("900", "-900", "1")
    assert ctl.triggers == 10
    assert _ok(cmd("STA"))[:3] == ("ARMED", "6", "10")  # it stays loaded: RUN plays it again
    _ok(cmd("RUN"))
    clock.now += 1.0
    assert ctl.triggers == 20


def test_waveform_without_trigger_and_stop(ctl, cmd, clock):
    _load(cmd, [(0, 0), (10, 10), (20, 20), (30, 30)], dwell_us=1000, trigger=0)
    _ok(cmd("RUN"))
    clock.now += 0.0015
    _ok(cmd("STP"))
    assert _ok(cmd("PRG")) == ("1", "4", "STOPPED")
    assert ctl.triggers == 0
    assert ctl.position() == (10, 10)


def test_waveform_loading_rules(cmd):
    assert _err(cmd("RUN")) == 7  # not armed
    assert _err(cmd("PTS", 1, 2)) == 7  # no WAV
    assert _err(cmd("WAV", 0, 1000, 1)) == 4
    assert _err(cmd("WAV", 4097, 1000, 1)) == 4
    assert _err(cmd("WAV", 2, 10, 1)) == 4  # dwell below 50 us
    _ok(cmd("WAV", 2, 1000, 1))
    assert _err(cmd("PTS", 1)) == 3  # odd count
    assert _err(cmd("PTS", 1, 40000)) == 4
    assert _err(cmd("PTS", 1, 2, 3, 4, 5, 6)) == 3  # more than declared
    assert _err(cmd("RUN")) == 7  # not fully loaded
    assert _ok(cmd("PTS", 1, 2, 3, 4)) == ("2", "2")
    _ok(cmd("RUN"))


def test_a_repeated_line_is_answered_but_not_executed(ctl):
    line = frame("5 TRG")
    first = ctl.handle_line(line)
    assert ctl.handle_line(line) == first
    assert ctl.triggers == 1
    ctl.handle_line(frame("6 TRG"))
    assert ctl.triggers == 2


def test_laser_power_and_interlock(ctl, cmd):
    assert _ok(cmd("PWR", "0.12346")) == ("0.1235",)  # 0.1 mW resolution
    assert ctl.power == pytest.approx(0.1235)
    assert _err(cmd("PWR", "0.6")) == 4
    assert _err(cmd("PWR", "nan")) == 3
    _ok(cmd("LAS", 1))
    assert ctl.laser_on
    ctl.set_interlock(False)
    assert not ctl.laser_on  # the hardware cuts emission
    assert _ok(cmd("ILK")) == ("0",)
    assert _err(cmd("LAS", 1)) == 5
    assert _ok(cmd("STA"))[3:] == ("0", f"{ctl.power:.4f}", "0")


def test_reset_forgets_everything_but_the_interlock(ctl, cmd, clock):
    _ok(cmd("MOV", 1000, 1000))
    _ok(cmd("PWR", "0.2"))
    _ok(cmd("LAS", 1))
    _load(cmd, [(0, 0)])
    ctl.set_interlock(True)
    boot = parse_reply(ctl.reset().lstrip(b"\n"))
    assert boot.boot == 2
    clock.now += 1
    assert _ok(cmd("POS")) == ("0", "0", "1")
    assert _ok(cmd("STA")) == ("IDLE", "0", "0", "0", "0.0000", "1")
    assert _ok(cmd("PRG")) == ("0", "0", "IDLE")
    assert _ok(cmd("IDN"))[3] == "2"
