"""What the emulated controller does with each command: mirrors that slew and settle, a waveform played in
real time, the camera trigger output, the laser and its interlock. No I/O: ``pty_emulator.py`` puts it on
a pseudo-terminal.

Time comes from ``clock`` (seconds, monotonic), so the model can be tested by setting the clock by hand.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from .protocol import (
    POINTS_PER_LINE,
    POWER_RESOLUTION,
    ChecksumError,
    Command,
    ControllerState,
    ErrorCode,
    ProtocolError,
    RangeError,
    RunState,
    Verb,
    format_boot,
    format_error,
    format_ok,
    format_power,
    parse_command,
    parse_flag,
    parse_float,
    parse_int,
    peek_seq,
)

INT16_MIN, INT16_MAX = -32768, 32767


@dataclass(frozen=True)
class ControllerSpec:
    """The emulated controller's identity and physics."""

    model: str = "DSG-2"
    firmware: str = "1.4.0"
    serial: str = "EMU00001"
    slew_rate: float = 2.0e6  # command units per second on each axis
    settle_time: float = 0.5e-3  # seconds from arrival to settled
    max_power: float = 0.5  # watts
    max_points: int = 4096
    min_dwell_us: int = 50
    max_dwell_us: int = 10_000_000


class _Refused(Exception):
    def __init__(self, code: ErrorCode, text: str) -> None:
        super().__init__(text)
        self.code = code


@dataclass
class _Waveform:
    count: int
    dwell: float  # seconds per point
    trigger: bool
    points: list[tuple[int, int]] = field(default_factory=list)
    started: float | None = None  # clock time of RUN while playing
    completed: int = 0  # points completed by the last run
    run: RunState = RunState.IDLE

    @property
    def loaded(self) -> bool:
        return len(self.points) == self.count


def _xy(args: Sequence[str]) -> tuple[int, int]:
    x = parse_int(args[0], low=INT16_MIN, high=INT16_MAX, what="x")
    y = parse_int(args[1], low=INT16_MIN, high=INT16_MAX, what="y")
    return x, y


class EmulatedController:
    """A galvo controller with a laser output, answering protocol lines (``handle_line``)."""

    def __init__(
        self, spec: ControllerSpec | None = None, *, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.spec = spec or ControllerSpec()
        self._clock = clock
        self._lock = threading.RLock()
        self.boot_number = 0
        self._interlock_closed = True  # a switch on the sphere: survives a reset
        self.reset()

    # State ---------------------------------------------------------------------------------------------

    def reset(self) -> bytes:
        """Power-cycle: forget position, waveform, triggers and laser state; return the boot line."""
        with self._lock:
            self.boot_number = (self.boot_number + 1) % 65536
            self._origin = self._target = (0, 0)
            self._move_start, self._move_time = -math.inf, 0.0  # at rest since power-up
            self._wave: _Waveform | None = None
            self._triggers = 0
            self.laser_on = False
            self.power = 0.0
            self.last_error = 0
            self._last_line: bytes | None = None
            self._last_reply = b""
            s = self.spec
            return format_boot(s.model, s.firmware, s.serial, self.boot_number)

    def _settle(self, wave: _Waveform) -> float:
        return min(self.spec.settle_time, wave.dwell / 2)

    def _finish(self, wave: _Waveform, end: float, *, stopped: bool = False) -> None:
        """Stop the playing ``wave`` at clock time ``end``: count its triggers, leave the mirrors there."""
        assert wave.started is not None
        elapsed = end - wave.started
        completed = min(wave.count, math.floor(elapsed / wave.dwell))
        if wave.trigger:
            self._triggers += min(
                wave.count, max(0, math.floor((elapsed - self._settle(wave)) / wave.dwell) + 1)
            )
        index = min(wave.count - 1, completed)
        self._origin = self._target = wave.points[index]
        self._move_start, self._move_time = wave.started + index * wave.dwell, 0.0  # when it got there
        wave.started, wave.completed = None, completed
        wave.run = RunState.STOPPED if stopped else RunState.DONE

    def _update(self, now: float) -> _Waveform | None:
        """Finish a waveform whose time is up; return the one still playing, if any."""
        wave = self._wave
        if wave is None or wave.started is None:
            return None
        end = wave.started + wave.count * wave.dwell
        if now >= end:
            self._finish(wave, end)
            return None
        return wave

    def _readback(self, now: float) -> tuple[int, int]:
        wave = self._update(now)
        if wave is not None:
            assert wave.started is not None
            return wave.points[min(wave.count - 1, math.floor((now - wave.started) / wave.dwell))]
        frac = 1.0 if self._move_time == 0 else min(1.0, (now - self._move_start) / self._move_time)
        (ox, oy), (tx, ty) = self._origin, self._target
        return round(ox + (tx - ox) * frac), round(oy + (ty - oy) * frac)

    def _settled(self, now: float) -> bool:
        arrived = self._move_start + self._move_time + self.spec.settle_time
        return self._update(now) is None and now >= arrived

    def _state(self, now: float) -> ControllerState:
        if self._update(now) is not None:
            return ControllerState.RUNNING
        if not self._settled(now):
            return ControllerState.MOVING
        if self._wave is not None and self._wave.loaded:
            return ControllerState.ARMED
        return ControllerState.IDLE

    def _trigger_count(self, now: float) -> int:
        wave = self._update(now)
        if wave is None or not wave.trigger:
            return self._triggers
        assert wave.started is not None
        fired = math.floor((now - wave.started - self._settle(wave)) / wave.dwell) + 1
        return self._triggers + min(wave.count, max(0, fired))

    def position(self) -> tuple[int, int]:
        """The read-back position now, command units."""
        with self._lock:
            return self._readback(self._clock())

    @property
    def target(self) -> tuple[int, int]:
        """Where the mirrors are going (or are), command units."""
        with self._lock:
            self._update(self._clock())
            return self._target

    def settled(self) -> bool:
        with self._lock:
            return self._settled(self._clock())

    def state(self) -> ControllerState:
        with self._lock:
            return self._state(self._clock())

    @property
    def triggers(self) -> int:
        """Trigger pulses sent since the last boot (``TRG`` and waveform points)."""
        with self._lock:
            return self._trigger_count(self._clock())

    @property
    def interlock_closed(self) -> bool:
        return self._interlock_closed

    def set_interlock(self, closed: bool) -> None:
        """Close or open the sphere's interlock; opening it switches emission off, as the hardware does."""
        with self._lock:
            self._interlock_closed = closed
            if not closed and self.laser_on:
                self.laser_on = False
                self.last_error = int(ErrorCode.INTERLOCK_OPEN)

    # Protocol ------------------------------------------------------------------------------------------

    def handle_line(self, line: bytes) -> bytes | None:
        """The reply to one received line (newline optional), or None for an empty line.

        A line identical to the last one executed (same sequence number, same text) is not executed again:
        its reply is repeated, so a driver may resend a command whose reply it could not read.
        """
        line = line.rstrip(b"\r\n")
        if not line:
            return None
        with self._lock:
            try:
                command = parse_command(line)
            except ChecksumError:
                return self._error(peek_seq(line), ErrorCode.BAD_CHECKSUM, "bad checksum")
            except ProtocolError as exc:
                return self._error(peek_seq(line), ErrorCode.BAD_ARGUMENT, str(exc))
            if line == self._last_line:
                return self._last_reply
            reply = self._execute(command)
            self._last_line, self._last_reply = line, reply
            return reply

    def _error(self, seq: int | None, code: ErrorCode, text: str) -> bytes:
        self.last_error = int(code)
        return format_error(seq, code, text)

    def _execute(self, command: Command) -> bytes:
        handler = getattr(self, f"_do_{command.verb.lower()}", None)
        if command.verb not in Verb.__members__ or handler is None:
            return self._error(command.seq, ErrorCode.UNKNOWN_COMMAND, f"unknown command {command.verb}")
        try:
            fields: tuple[object, ...] = handler(command.args, self._clock())
        except _Refused as exc:
            return self._error(command.seq, exc.code, str(exc))
        except RangeError as exc:
            return self._error(command.seq, ErrorCode.OUT_OF_RANGE, str(exc))
        except ValueError as exc:
            return self._error(command.seq, ErrorCode.BAD_ARGUMENT, str(exc))
        return format_ok(command.seq, *fields)

    @staticmethod
    def _arity(args: Sequence[str], count: int, verb: Verb) -> None:
        if len(args) != count:
            raise ValueError(f"{verb} takes {count} argument{'s' * (count != 1)}, not {len(args)}")

    def _refuse_if_running(self, now: float, what: str) -> None:
        if self._update(now) is not None:
            raise _Refused(ErrorCode.BUSY, f"a waveform is running: cannot {what}")

    def _do_idn(self, args: Sequence[str], now: float) -> tuple[object, ...]:
        self._arity(args, 0, Verb.IDN)
        s = self.spec
        return s.model, s.firmware, s.serial, self.boot_number

    def _do_cap(self, args: Sequence[str], now: float) -> tuple[object, ...]:
        self._arity(args, 0, Verb.CAP)
        s = self.spec
        return format_power(s.max_power), s.max_points, s.min_dwell_us, s.max_dwell_us

    def _do_mov(self, args: Sequence[str], now: float) -> tuple[object, ...]:
        self._arity(args, 2, Verb.MOV)
        target = _xy(args)
        self._refuse_if_running(now, "move")
        self._origin = self._readback(now)
        self._target, self._move_start = target, now
        distance = max(abs(target[0] - self._origin[0]), abs(target[1] - self._origin[1]))
        self._move_time = distance / self.spec.slew_rate
        return ()

    def _do_pos(self, args: Sequence[str], now: float) -> tuple[object, ...]:
        self._arity(args, 0, Verb.POS)
        x, y = self._readback(now)
        return x, y, int(self._settled(now))

    def _do_sta(self, args: Sequence[str], now: float) -> tuple[object, ...]:
        self._arity(args, 0, Verb.STA)
        last, self.last_error = self.last_error, 0  # read and clear
        power = format_power(self.power)
        state, triggers = self._state(now), self._trigger_count(now)
        return state, last, triggers, int(self.laser_on), power, int(self._interlock_closed)

    def _do_wav(self, args: Sequence[str], now: float) -> tuple[object, ...]:
        self._arity(args, 3, Verb.WAV)
        s = self.spec
        count = parse_int(args[0], low=1, high=s.max_points, what="point count")
        dwell_us = parse_int(args[1], low=s.min_dwell_us, high=s.max_dwell_us, what="dwell (us)")
        trigger = parse_flag(args[2], what="trigger")
        self._refuse_if_running(now, "load a waveform")
        self._wave = _Waveform(count, dwell_us * 1e-6, trigger)
        return ()

    def _do_pts(self, args: Sequence[str], now: float) -> tuple[object, ...]:
        wave = self._wave
        if wave is None or wave.loaded:
            raise _Refused(ErrorCode.NOT_ARMED, "no waveform is being loaded: send WAV first")
        if not args or len(args) % 2 or len(args) > 2 * POINTS_PER_LINE:
            raise ValueError(f"PTS takes 1 to {POINTS_PER_LINE} x y pairs")
        points = [_xy(args[i : i + 2]) for i in range(0, len(args), 2)]
        if len(wave.points) + len(points) > wave.count:
            raise ValueError(f"more points than the {wave.count} declared")
        wave.points.extend(points)
        return len(wave.points), wave.count

    def _do_run(self, args: Sequence[str], now: float) -> tuple[object, ...]:
        self._arity(args, 0, Verb.RUN)
        self._refuse_if_running(now, "start it again")
        wave = self._wave
        if wave is None or not wave.loaded:
            raise _Refused(ErrorCode.NOT_ARMED, "no waveform is armed")
        wave.started, wave.completed, wave.run = now, 0, RunState.RUNNING
        return ()

    def _do_prg(self, args: Sequence[str], now: float) -> tuple[object, ...]:
        self._arity(args, 0, Verb.PRG)
        wave = self._wave
        if wave is None:
            return 0, 0, RunState.IDLE
        if self._update(now) is not None:
            assert wave.started is not None
            return min(wave.count, math.floor((now - wave.started) / wave.dwell)), wave.count, wave.run
        return wave.completed, wave.count, wave.run

    def _do_stp(self, args: Sequence[str], now: float) -> tuple[object, ...]:
        self._arity(args, 0, Verb.STP)
        wave = self._update(now)
        if wave is not None:
            self._finish(wave, now, stopped=True)
        return ()

    def _do_trg(self, args: Sequence[str], now: float) -> tuple[object, ...]:
        self._arity(args, 0, Verb.TRG)
        self._refuse_if_running(now, "trigger by hand")
        self._triggers += 1
        return (self._triggers,)

    def _do_las(self, args: Sequence[str], now: float) -> tuple[object, ...]:
        self._arity(args, 1, Verb.LAS)
        on = parse_flag(args[0], what="laser")
        if on and not self._interlock_closed:
            raise _Refused(ErrorCode.INTERLOCK_OPEN, "interlock open: emission not allowed")
        self.laser_on = on
        return ()

    def _do_pwr(self, args: Sequence[str], now: float) -> tuple[object, ...]:
        self._arity(args, 1, Verb.PWR)
        watts = parse_float(args[0], what="power")
        if not 0.0 <= watts <= self.spec.max_power:
            raise RangeError(f"power {args[0]} W outside 0..{format_power(self.spec.max_power)}")
        self.power = round(watts / POWER_RESOLUTION) * POWER_RESOLUTION
        return (format_power(self.power),)

    def _do_ilk(self, args: Sequence[str], now: float) -> tuple[object, ...]:
        self._arity(args, 0, Verb.ILK)
        return (int(self._interlock_closed),)
