"""``SerialGalvo``: a serial controller's 2-axis galvo, with hardware-timed waveforms and a camera trigger.

It implements ``instrument.devices.Galvo``; positions and waveform points are checked against its limits
before anything is sent (``instrument.limits``). Every call takes ``timeout`` in seconds; when a call is given
none, the device's ``timeout`` (the plugin option) applies. What the driver does when the line or the
controller misbehaves is in ``line.py``, ``connection.py`` and docs/serial-protocol.md.

After a controller reset the galvo is sent back to its last target. A waveform armed but not yet started is
loaded again by ``start_waveform``; one that was playing is lost, and ``wait_waveform`` says so
(``CommandInterrupted``).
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
from dualstage.instrument.limits import GalvoLimits

from .connection import DEFAULT_BAUDRATE, CommandInterrupted, ControllerRefused
from .device import CLOSE_TIMEOUT, SerialDevice
from .protocol import POINTS_PER_LINE, ControllerState, ErrorCode, RunState, Verb

#: How often waits poll the controller, seconds.
SETTLE_POLL = 0.002
WAVEFORM_POLL = 0.01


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


@dataclass(frozen=True)
class _Armed:
    points: list[tuple[int, int]]
    dwell_us: int
    trigger: bool
    resets: int  # the link's reset count when it was loaded


class SerialGalvo(SerialDevice):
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
