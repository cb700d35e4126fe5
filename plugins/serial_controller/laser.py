"""``SerialLaser``: the laser output of a serial galvo controller, on the same connection as its galvo.

It implements ``instrument.devices.Laser``; the power is checked against its limits before anything is sent
(``instrument.limits``). Every call takes ``timeout`` in seconds; when a call is given none, the device's
``timeout`` (the plugin option) applies.

After a controller reset the laser is *not* switched back on: a beam that turns itself on again is a hazard,
and a scan that carried on would record wrong frames unawares. Its next ``set_power``, ``set_enabled(True)``
or ``interlock_closed`` (the question a scan asks before it keeps a block's frames) raises ``CommandRefused``
saying what was lost, once; ``enabled`` is False from the moment the link notices the reset.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from dualstage.instrument.devices import DEFAULT_TIMEOUT
from dualstage.instrument.errors import CommandRefused, DeviceError
from dualstage.instrument.limits import LaserLimits

from .connection import DEFAULT_BAUDRATE, CommandInterrupted, ControllerRefused
from .device import CLOSE_TIMEOUT, SerialDevice
from .protocol import ErrorCode, Verb, format_power, parse_flag, parse_float


class SerialLaser(SerialDevice):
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
        """Whether the interlock (the sphere closed) permits emission; ``CommandRefused`` when the controller
        reset since the laser was last on (noticed now or before; see the module docstring)."""
        fields = self._request("read interlock", Verb.ILK, timeout=self._seconds(timeout))
        self._report_reset("read interlock")
        try:
            closed = parse_flag(fields[0], what="interlock")
        except (ValueError, IndexError):
            raise DeviceError(self.name, "read interlock", f"unexpected reply {' '.join(fields)!r}") from None
        if not closed:
            self._enabled = False  # the controller cuts emission when the interlock opens
        return closed
