"""``SerialGalvo`` and ``SerialLaser``: the two devices of one serial galvo controller, on one connection.

Both implement the ``instrument.devices`` Protocols; limits are checked here, before anything is sent
(``instrument.limits``). Every call takes ``timeout`` in seconds; when a call is given none, the device's
``timeout`` (the plugin option) applies. What the driver does when the line or the controller misbehaves is in
``connection.py`` and docs/serial-protocol.md.

After a controller reset the galvo is sent back to its last target. The laser is *not* switched back on: a
beam that turns itself on again is a hazard, and a scan that carried on would record wrong frames unawares.
Its next ``set_power`` or ``set_enabled(True)`` raises ``CommandRefused`` saying what was lost.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dualstage.instrument.devices import DEFAULT_TIMEOUT
from dualstage.instrument.errors import (
    CommandRefused,
    DeviceDisconnected,
    DeviceError,
    DeviceTimeout,
    OutOfLimits,
)
from dualstage.instrument.limits import GalvoLimits, LaserLimits

from .connection import (
    DEFAULT_BAUDRATE,
    Capabilities,
    CommandInterrupted,
    ControllerLink,
    ControllerRefused,
    Identity,
    acquire_link,
    release_link,
)
from .protocol import (
    POINTS_PER_LINE,
    PROTOCOL_VERSION,
    ControllerState,
    ErrorCode,
    RunState,
    Verb,
    format_power,
    parse_flag,
    parse_float,
)

#: How often waits poll the controller, seconds.
SETTLE_POLL = 0.002
WAVEFORM_POLL = 0.01
#: Timeout of the best-effort commands ``close`` sends (laser off, waveform stop), seconds.
CLOSE_TIMEOUT = 0.5


def _remaining(deadline: float) -> float:
    return max(0.0, deadline - time.monotonic())


def _ints(device: str, operation: str, fields: tuple[str, ...], count: int) -> list[int]:
    try:
        if len(fields) < count:
            raise ValueError
        return [int(f) for f in fields[:count]]
    except ValueError:
        raise DeviceError(device, operation, f"unexpected reply {' '.join(fields)!r}") from None


@dataclass(frozen=True)
class GalvoStatus:
    """What ``STA`` reports: the mirrors' state, the last error code (0: none; read and cleared) and the
    number of trigger pulses since the controller booted."""

    state: ControllerState
    last_error: int
    triggers: int


class _SerialDevice:
    """What the galvo and the laser share: the port, the link, connect/close and the identity."""

    kind = "device"

    def __init__(self, port: str, *, baudrate: int, timeout: float) -> None:
        self._port = port
        self._baudrate = baudrate
        self._timeout = timeout
        self._link: ControllerLink | None = None
        self._identity: Identity | None = None
        self._capabilities: Capabilities | None = None

    @property
    def name(self) -> str:
        return f"serial {self.kind} on {self._port}"

    @property
    def connected(self) -> bool:
        return self._link is not None and self._link.is_open

    def _seconds(self, timeout: float | None) -> float:
        seconds = self._timeout if timeout is None else float(timeout)
        if not (math.isfinite(seconds) and seconds >= 0):
            raise ValueError(f"{self.name}: timeout must be a finite number of seconds, not {timeout!r}")
        return seconds

    def connect(self, *, timeout: float | None = None) -> None:
        """Open the port (shared with the other device of this controller) and identify the controller."""
        seconds = self._seconds(timeout)
        if self._link is not None:  # connected before: reopen a lost port, if it is lost
            self._link.open(self.name, timeout=seconds)
            self._after_connect(seconds)
            return
        link = acquire_link(self._port, self._baudrate, self)
        try:
            link.open(self.name, timeout=seconds)
            self._identity, self._capabilities = link.identity, link.capabilities
            self._link = link
            link.add_listener(self)
            self._after_connect(seconds)
        except BaseException:
            self._link = None
            link.remove_listener(self)
            release_link(link, self)
            raise

    def _after_connect(self, timeout: float) -> None:
        pass

    def _before_close(self) -> None:
        pass

    def close(self) -> None:
        """Release the port (closed when the other device has released it too); safe to call twice."""
        link = self._link
        if link is None:
            return
        try:
            if link.is_open:
                self._before_close()
        finally:
            self._link = None
            link.remove_listener(self)
            release_link(link, self)

    def on_reset(self) -> None:
        """The controller reset (``connection.ResetListener``)."""

    def restore_commands(self) -> list[tuple[str, ...]]:
        return []

    def _require(self, operation: str) -> ControllerLink:
        if self._link is None:
            raise DeviceDisconnected(self.name, operation, "not connected (call connect first)")
        return self._link

    def _request(
        self,
        operation: str,
        verb: Verb,
        *args: object,
        timeout: float,
        repeatable: bool = True,
        reset_aborts: bool = False,
    ) -> tuple[str, ...]:
        link = self._require(operation)
        return link.request(
            self.name,
            operation,
            verb,
            *map(str, args),
            timeout=timeout,
            repeatable=repeatable,
            reset_aborts=reset_aborts,
        )

    def _describe_controller(self) -> dict[str, Any]:
        ident = self._identity
        return {
            "driver": f"serial-{self.kind}",
            "model": ident.model if ident else None,
            "firmware": ident.firmware if ident else None,
            "serial_number": ident.serial_number if ident else None,
            "port": self._port,
            "baudrate": self._baudrate,
            "protocol_version": PROTOCOL_VERSION,
        }


@dataclass(frozen=True)
class _Armed:
    points: list[tuple[int, int]]
    dwell_us: int
    trigger: bool
    resets: int  # the link's reset count when it was loaded


class SerialGalvo(_SerialDevice):
    """The 2-axis galvo of a serial controller (``instrument.devices.Galvo``), with hardware-timed waveforms.

    Parameters
    ----------
    port : str
        Serial device (``/dev/ttyUSB0``, ``/dev/serial/by-id/...``) or a pyserial URL.
    baudrate : int
        Line speed; the laser on the same controller must use the same.
    timeout : float
        Seconds a call waits when it is given no ``timeout``.
    limits : GalvoLimits, optional
        Soft limits, command units (default: the whole 16-bit range).
    """

    kind = "galvo"

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = DEFAULT_BAUDRATE,
        timeout: float = DEFAULT_TIMEOUT,
        limits: GalvoLimits | None = None,
    ) -> None:
        super().__init__(port, baudrate=baudrate, timeout=timeout)
        self._limits = limits or GalvoLimits()
        self._target: tuple[int, int] | None = None
        self._armed: _Armed | None = None
        self._run_resets: int | None = None  # the link's reset count at start_waveform, while one may play

    @property
    def limits(self) -> GalvoLimits:
        return self._limits

    @property
    def supports_waveform(self) -> bool:
        return True

    def describe(self) -> dict[str, Any]:
        caps = self._capabilities
        return {
            **self._describe_controller(),
            "limits": asdict(self._limits),
            "waveform": {
                "max_points": caps.max_points if caps else None,
                "min_dwell": caps.min_dwell if caps else None,
                "max_dwell": caps.max_dwell if caps else None,
            },
        }

    def restore_commands(self) -> list[tuple[str, ...]]:
        if self._target is None:
            return []
        return [(Verb.MOV, str(self._target[0]), str(self._target[1]))]

    def _before_close(self) -> None:
        if self._run_resets is not None:
            with contextlib.suppress(DeviceError):  # closing must not fail
                self._request("stop waveform", Verb.STP, timeout=CLOSE_TIMEOUT)
            self._run_resets = None

    # Moves ---------------------------------------------------------------------------------------------

    def move(self, x: int, y: int, *, timeout: float | None = None) -> None:
        """Start a move to ``(x, y)`` command units; ``OutOfLimits`` (nothing sent) outside ``limits``."""
        xi, yi = self._limits.check(self.name, x, y)
        self._request(f"move to ({xi}, {yi})", Verb.MOV, xi, yi, timeout=self._seconds(timeout))
        self._target = (xi, yi)

    def _read_position(self, operation: str, timeout: float) -> tuple[int, int, bool]:
        fields = self._request(operation, Verb.POS, timeout=timeout)
        x, y, settled = _ints(self.name, operation, fields, 3)
        return x, y, bool(settled)

    def position(self, *, timeout: float | None = None) -> tuple[int, int]:
        """The read-back position (the controller's encoders), command units."""
        x, y, _ = self._read_position("read position", self._seconds(timeout))
        return x, y

    def wait_settled(self, *, timeout: float | None = None) -> None:
        """Return once the controller reports the mirrors settled at the last target."""
        seconds = self._seconds(timeout)
        deadline = time.monotonic() + seconds
        operation = "wait for the mirrors to settle" + (f" at {self._target}" if self._target else "")
        while True:
            x, y, settled = self._read_position(operation, _remaining(deadline))
            if settled:
                return
            time.sleep(min(SETTLE_POLL, _remaining(deadline)))
            if time.monotonic() >= deadline:
                raise DeviceTimeout(self.name, operation, f"not settled within {seconds:g} s (at ({x}, {y}))")

    def status(self, *, timeout: float | None = None) -> GalvoStatus:
        fields = self._request("read status", Verb.STA, timeout=self._seconds(timeout))
        try:
            state = ControllerState(fields[0])
        except (ValueError, IndexError):
            raise DeviceError(self.name, "read status", f"unexpected reply {' '.join(fields)!r}") from None
        last_error, triggers = _ints(self.name, "read status", fields[1:], 2)
        return GalvoStatus(state, last_error, triggers)

    def trigger(self, *, timeout: float | None = None) -> int:
        """Send one camera trigger pulse now; returns the controller's trigger count since it booted."""
        fields = self._request("trigger", Verb.TRG, timeout=self._seconds(timeout), repeatable=False)
        return _ints(self.name, "trigger", fields, 1)[0]

    # Waveforms -----------------------------------------------------------------------------------------

    def arm_waveform(
        self,
        points: NDArray[np.int32],
        *,
        dwell: float,
        trigger: bool = True,
        timeout: float | None = None,
    ) -> None:
        """Load ``points`` (shape (N, 2), command units), ``dwell`` seconds each, pulsing the camera trigger
        once per point when ``trigger``. ``OutOfLimits`` (nothing sent) for a point outside ``limits``, too
        many points or a dwell the controller cannot play."""
        array = np.asarray(points)
        if array.ndim != 2 or array.shape[1] != 2 or len(array) == 0:
            raise ValueError(
                f"{self.name}: waveform points must have shape (N, 2) with N >= 1, not {array.shape}"
            )
        count = len(array)
        operation = f"arm waveform ({count} points)"
        pairs = self._check_points(operation, array)
        link = self._require(operation)
        caps = link.capabilities
        assert caps is not None  # known once connected
        if count > caps.max_points:
            raise OutOfLimits(self.name, operation, f"the controller takes at most {caps.max_points} points")
        seconds = float(dwell)
        dwell_us = round(seconds * 1e6) if math.isfinite(seconds) else -1
        if not round(caps.min_dwell * 1e6) <= dwell_us <= round(caps.max_dwell * 1e6):
            raise OutOfLimits(
                self.name, operation, f"dwell {dwell!r} s outside [{caps.min_dwell:g}, {caps.max_dwell:g}] s"
            )
        deadline = time.monotonic() + self._seconds(timeout)
        self._armed = None
        with link.lock:
            self._load(_Armed(pairs, dwell_us, bool(trigger), link.resets), operation, deadline)

    def _check_points(self, operation: str, array: NDArray[Any]) -> list[tuple[int, int]]:
        lim = self._limits
        x, y = array[:, 0], array[:, 1]
        with np.errstate(invalid="ignore"):
            good = (x >= lim.x_min) & (x <= lim.x_max) & (y >= lim.y_min) & (y <= lim.y_max)
            if not np.issubdtype(array.dtype, np.integer):
                good &= np.isfinite(x) & np.isfinite(y) & (x == np.round(x)) & (y == np.round(y))
        if not good.all():
            i = int(np.argmin(good))
            try:
                lim.check(self.name, x[i].item(), y[i].item())  # says which axis and why
            except OutOfLimits as exc:
                raise OutOfLimits(self.name, operation, f"point {i}: {exc.reason}") from None
            raise OutOfLimits(self.name, operation, f"point {i} ({x[i]}, {y[i]}) is not a command position")
        return [(int(a), int(b)) for a, b in array.tolist()]

    def _load(self, wave: _Armed, operation: str, deadline: float) -> None:
        """Upload ``wave``; once more from the start if the controller resets during the upload."""
        link = self._require(operation)
        for attempt in (1, 2):
            resets = link.resets
            try:
                self._upload(wave, operation, deadline)
            except (CommandInterrupted, ControllerRefused):
                if link.resets == resets:
                    raise  # a refusal of its own, not the reset's
                if attempt == 2:
                    raise DeviceDisconnected(
                        self.name, operation, "the controller reset twice while the waveform was loading"
                    ) from None
                continue
            if link.resets == resets:
                self._armed = _Armed(wave.points, wave.dwell_us, wave.trigger, resets)
                return
        raise DeviceDisconnected(
            self.name, operation, "the controller reset twice while the waveform was loading"
        )

    def _upload(self, wave: _Armed, operation: str, deadline: float) -> None:
        count = len(wave.points)
        self._request(
            operation,
            Verb.WAV,
            count,
            wave.dwell_us,
            int(wave.trigger),
            timeout=_remaining(deadline),
            repeatable=False,
        )
        loaded = 0
        for start in range(0, count, POINTS_PER_LINE):
            args = [v for point in wave.points[start : start + POINTS_PER_LINE] for v in point]
            fields = self._request(operation, Verb.PTS, *args, timeout=_remaining(deadline), repeatable=False)
            loaded = _ints(self.name, operation, fields, 1)[0]
        if loaded != count:
            raise DeviceError(self.name, operation, f"the controller holds {loaded} of the {count} points")

    def start_waveform(self, *, timeout: float | None = None) -> None:
        """Start playing the armed waveform; returns at once. A waveform that a controller reset erased before
        it played is loaded again first."""
        operation = "start waveform"
        armed = self._armed
        if armed is None:
            raise CommandRefused(self.name, operation, "no waveform is armed (call arm_waveform first)")
        link = self._require(operation)
        deadline = time.monotonic() + self._seconds(timeout)
        with link.lock:
            for attempt in (1, 2):
                if link.resets != armed.resets:
                    self._load(armed, operation, deadline)
                    armed = self._armed
                    assert armed is not None
                try:
                    self._request(operation, Verb.RUN, timeout=_remaining(deadline), repeatable=False)
                except ControllerRefused as exc:
                    if exc.code != ErrorCode.NOT_ARMED or link.resets == armed.resets or attempt == 2:
                        raise
                    continue  # reset noticed just before RUN: load it again
                self._run_resets = link.resets
                return

    def wait_waveform(self, *, timeout: float | None = None) -> None:
        """Return when the waveform has played to its end. ``DeviceTimeout`` if not within ``timeout``;
        ``CommandInterrupted`` (a ``DeviceTimeout``) if the controller reset while it played: the mirrors are
        back at the last move target, and ``start_waveform`` loads it again and plays it from the start."""
        operation = "wait for the waveform"
        if self._run_resets is None:
            raise CommandRefused(self.name, operation, "no waveform was started")
        link = self._require(operation)
        seconds = self._seconds(timeout)
        deadline = time.monotonic() + seconds
        done = 0
        while True:
            fields = self._request(operation, Verb.PRG, timeout=_remaining(deadline))
            if link.resets != self._run_resets:
                self._run_resets = None
                raise CommandInterrupted(
                    self.name,
                    operation,
                    f"the controller reset during the waveform (after at least {done} points); the mirrors "
                    f"were sent back to {self._target or (0, 0)}; start_waveform loads it again and plays it "
                    "from its first point",
                )
            done, count = _ints(self.name, operation, fields, 2)
            run = fields[2] if len(fields) > 2 else ""
            if run == RunState.DONE:
                self._run_resets = None
                if self._armed is not None:
                    self._target = self._armed.points[-1]
                return
            if run != RunState.RUNNING:
                self._run_resets = None
                raise CommandRefused(
                    self.name, operation, f"the waveform is not playing ({run} at point {done})"
                )
            time.sleep(min(WAVEFORM_POLL, _remaining(deadline)))
            if time.monotonic() >= deadline:
                raise DeviceTimeout(
                    self.name, operation, f"not finished within {seconds:g} s (point {done} of {count})"
                )


class SerialLaser(_SerialDevice):
    """The laser output of a serial controller (``instrument.devices.Laser``).

    ``max_power`` (W) caps the power below the controller's maximum; the limit is the smaller of the two once
    connected, and ``max_power`` (0 W if not given) before. ``enabled`` and ``power`` are what the driver last
    set or read: the controller switches emission off by itself when the interlock opens, which
    ``interlock_closed`` notices.
    """

    kind = "laser"

    def __init__(
        self,
        port: str,
        *,
        baudrate: int = DEFAULT_BAUDRATE,
        timeout: float = DEFAULT_TIMEOUT,
        max_power: float | None = None,
    ) -> None:
        super().__init__(port, baudrate=baudrate, timeout=timeout)
        self._max_power = max_power
        self._enabled = False
        self._power = 0.0
        self._lost: tuple[bool, float] | None = None  # (enabled, power) a reset took away, not yet reported

    @property
    def limits(self) -> LaserLimits:
        caps = self._capabilities
        if caps is None:
            return LaserLimits(max_power=self._max_power or 0.0)
        if self._max_power is None:
            return LaserLimits(max_power=caps.max_power)
        return LaserLimits(max_power=min(self._max_power, caps.max_power))

    @property
    def enabled(self) -> bool:
        return self._enabled

    @property
    def power(self) -> float:
        return self._power

    def describe(self) -> dict[str, Any]:
        caps = self._capabilities
        return {
            **self._describe_controller(),
            "limits": asdict(self.limits),
            "controller_max_power": caps.max_power if caps else None,
        }

    def _after_connect(self, timeout: float) -> None:
        fields = self._request("read laser state", Verb.STA, timeout=timeout)
        try:
            self._enabled = parse_flag(fields[3], what="laser")
            self._power = parse_float(fields[4], what="power")
        except (ValueError, IndexError):
            raise DeviceError(
                self.name, "read laser state", f"unexpected reply {' '.join(fields)!r}"
            ) from None

    def _before_close(self) -> None:
        try:
            self._request("switch the laser off", Verb.LAS, 0, timeout=CLOSE_TIMEOUT)
            self._enabled = False
        except DeviceError:
            pass  # closing must not fail; the controller's own interlock remains

    def on_reset(self) -> None:
        if self._enabled or self._power > 0:
            self._lost = (self._enabled, self._power)
        self._enabled, self._power = False, 0.0

    def _report_reset(self, operation: str, *, interrupted: bool = False) -> None:
        lost, self._lost = self._lost, None
        if lost is None and not interrupted:
            return
        was = f" (it was {'on' if lost[0] else 'off'} at {lost[1]:g} W)" if lost else ""
        raise CommandRefused(
            self.name,
            operation,
            f"the controller reset: the laser is off and its power 0 W{was}; the driver does not restore "
            "them by itself: set the power and switch it on again",
        )

    def set_power(self, watts: float, *, timeout: float | None = None) -> float:
        """Set the output power, watts; returns the power the controller set (0.1 mW resolution)."""
        value = self.limits.check(self.name, watts)
        operation = f"set power {value:g} W"
        self._report_reset(operation)
        try:
            fields = self._request(
                operation,
                Verb.PWR,
                format_power(value),
                timeout=self._seconds(timeout),
                repeatable=False,
                reset_aborts=True,
            )
        except CommandInterrupted:
            self._report_reset(operation, interrupted=True)
            raise
        try:
            self._power = parse_float(fields[0], what="power")
        except (ValueError, IndexError):
            raise DeviceError(self.name, operation, f"unexpected reply {' '.join(fields)!r}") from None
        return self._power

    def set_enabled(self, on: bool, *, timeout: float | None = None) -> None:
        """Switch emission; ``CommandRefused`` (code INTERLOCK_OPEN) turning it on with the interlock open."""
        seconds = self._seconds(timeout)
        if not on:
            self._request("switch the laser off", Verb.LAS, 0, timeout=seconds)
            self._enabled = False
            return
        operation = "switch the laser on"
        self._report_reset(operation)
        try:
            self._request(operation, Verb.LAS, 1, timeout=seconds, repeatable=False, reset_aborts=True)
        except CommandInterrupted:
            self._report_reset(operation, interrupted=True)
            raise
        except ControllerRefused as exc:
            if exc.code == ErrorCode.INTERLOCK_OPEN:
                self._enabled = False
            raise
        self._enabled = True

    def interlock_closed(self, *, timeout: float | None = None) -> bool:
        """Whether the interlock (the sphere closed) permits emission."""
        fields = self._request("read interlock", Verb.ILK, timeout=self._seconds(timeout))
        try:
            closed = parse_flag(fields[0], what="interlock")
        except (ValueError, IndexError):
            raise DeviceError(self.name, "read interlock", f"unexpected reply {' '.join(fields)!r}") from None
        if not closed:
            self._enabled = False  # the controller cuts emission when the interlock opens
        return closed
