"""One connection to a serial galvo controller, shared by the galvo and the laser it drives: its recovery
from controller resets and lost ports, and the registry of one connection per port.

``ControllerLink.request`` sends one command (over a ``line.SerialLine``, which resends a command whose reply
was malformed and discards late replies) and returns its reply. The controller's and the port's failures are
handled here, once, for both devices (docs/serial-protocol.md, "Driver behaviour"):

- a boot line (the controller reset) makes the link identify the controller again and let each device restore
  what the controller forgot (the galvo its last target; the laser nothing: it reports the reset instead), and
  then repeat the interrupted command once; a command that must not run twice raises ``CommandInterrupted``;
- a lost port is reopened once (and the controller identified); a second failure is ``DeviceDisconnected``.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from dataclasses import dataclass
from typing import Protocol

from dualstage.instrument.errors import CommandRefused, DeviceDisconnected, DeviceError, DeviceTimeout

from .line import OPEN_ERRORS, BootSeen, PortLost, SerialLine, is_url
from .protocol import Boot, ErrorReply, Verb, error_label, parse_float

log = logging.getLogger(__name__)

DEFAULT_BAUDRATE = 115200


@dataclass(frozen=True)
class Identity:
    """What ``IDN`` reports; ``boot`` changes at every power-up or reset."""

    model: str
    firmware: str
    serial_number: str
    boot: int


@dataclass(frozen=True)
class Capabilities:
    """What ``CAP`` reports: the laser's maximum power (W), waveform size and dwell range (seconds)."""

    max_power: float
    max_points: int
    min_dwell: float
    max_dwell: float


class ControllerRefused(CommandRefused):
    """The controller answered ``ERR``: ``code`` (a ``protocol.ErrorCode`` value) and its ``text``."""

    def __init__(self, device: str, operation: str, code: int, text: str) -> None:
        self.code = code
        self.text = text
        super().__init__(device, operation, f"controller error {code} ({error_label(code)}): {text}")


class CommandInterrupted(DeviceTimeout):
    """The controller reset (or the port dropped) while a command that must not run twice was in flight
    (a trigger, a waveform's start or upload, a laser setting): the link is restored, the command is not
    repeated and whether it took effect is unknown. A timeout in kind: doing the step again is the remedy."""


class ResetListener(Protocol):
    """A device on the link that must know when the controller resets."""

    def on_reset(self) -> None:
        """The controller forgot its state: update what the device believes (no I/O)."""

    def restore_commands(self) -> list[tuple[str, ...]]:
        """Commands (verb, arguments...) that put back what the device wants restored after a reset."""


class ControllerLink:
    """The serial line to one controller. Thread-safe: one command at a time (``lock``, re-entrant)."""

    def __init__(self, port: str, baudrate: int = DEFAULT_BAUDRATE) -> None:
        self.port = port
        self.baudrate = baudrate
        self.lock = threading.RLock()
        self.identity: Identity | None = None
        self.capabilities: Capabilities | None = None
        #: Controller resets noticed since the link was made; devices compare it with what they last saw.
        self.resets = 0
        self._line = SerialLine(port, baudrate)
        self._needs_recovery = False
        self._listeners: list[ResetListener] = []
        self.users: set[int] = set()

    @property
    def is_open(self) -> bool:
        return self._line.is_open

    def add_listener(self, listener: ResetListener) -> None:
        with self.lock:
            if listener not in self._listeners:
                self._listeners.append(listener)

    def remove_listener(self, listener: ResetListener) -> None:
        with self.lock:
            if listener in self._listeners:
                self._listeners.remove(listener)

    # Opening and closing -------------------------------------------------------------------------------

    def open(self, device: str, *, timeout: float) -> None:
        """Open the port and identify the controller (no-op when open); after a loss, as ``request`` does."""
        with self.lock:
            if self._line.is_open:
                return
            deadline = time.monotonic() + timeout
            if self.identity is not None:
                self._reconnect(device, "connect", deadline, timeout, cause="reconnecting")
                return
            try:
                self._line.open()
            except OPEN_ERRORS as exc:
                raise DeviceDisconnected(device, "connect", f"cannot open {self.port}: {exc}") from exc
            try:
                self.identity = self._identify(device, "connect", deadline, timeout, boot_ok=True)
                reply = self._answer(device, "connect", Verb.CAP, (), deadline=deadline, timeout=timeout)
                self.capabilities = _capabilities(device, reply)
            except PortLost as lost:
                self._line.close()
                raise DeviceDisconnected(
                    device, "connect", f"lost {self.port}: {lost.cause}"
                ) from lost.__cause__
            except BootSeen:
                self._line.close()
                raise DeviceDisconnected(device, "connect", "the controller keeps resetting") from None
            except BaseException:
                self._line.close()
                raise

    def close(self) -> None:
        with self.lock:
            self._line.close()

    # Requests ------------------------------------------------------------------------------------------

    def request(
        self,
        device: str,
        operation: str,
        verb: str,
        *args: str,
        timeout: float,
        repeatable: bool = True,
        reset_aborts: bool = False,
    ) -> tuple[str, ...]:
        """Send one command and return the fields of its ``OK`` reply, within ``timeout`` seconds in all.

        ``repeatable`` says whether the command may be sent again after a controller reset or a lost port
        (moves and queries may; triggers, waveform start/upload and laser commands may not:
        ``CommandInterrupted``). With ``reset_aborts``, a reset noticed before the command is sent also raises
        ``CommandInterrupted`` (after the link is restored) instead of sending it to the reset controller.
        Raises ``ControllerRefused`` for an ``ERR`` reply, ``DeviceTimeout`` without a valid reply in time,
        ``DeviceDisconnected`` when the port is lost and reopening fails or the controller resets twice.
        """
        with self.lock:
            deadline = time.monotonic() + timeout
            reconnected = recovered = False
            if not self._line.is_open:
                reconnected = True
                self._reconnect(device, operation, deadline, timeout, cause="the connection was lost earlier")
            while True:
                try:
                    boot = self._line.drain()
                    if boot is not None:  # it reset while idle: restore it before this command runs
                        self._notice_reset(boot)
                    if self._needs_recovery:
                        if recovered:
                            raise self._reset_twice(device, operation)
                        recovered = True
                        self._recover(device, operation, deadline, timeout)
                        if reset_aborts:
                            raise CommandInterrupted(
                                device,
                                operation,
                                "the controller had reset; the link is restored, the command was not sent",
                            )
                    message = self._line.exchange(
                        device, operation, verb, args, deadline=deadline, timeout=timeout
                    )
                except BootSeen as seen:
                    self._notice_reset(seen.boot)
                    if recovered:
                        raise self._reset_twice(device, operation) from None
                    recovered = True
                    self._recover(device, operation, deadline, timeout)
                    if not repeatable:
                        raise CommandInterrupted(
                            device,
                            operation,
                            "the controller reset before answering; the link is restored but the command is "
                            "not sent again (whether it took effect is unknown)",
                        ) from None
                    continue
                except PortLost as lost:
                    if reconnected:
                        self._line.close()
                        raise DeviceDisconnected(
                            device, operation, f"connection to {self.port} lost again: {lost.cause}"
                        ) from lost.__cause__
                    reconnected = True
                    self._reconnect(device, operation, deadline, timeout, cause=lost.cause)
                    if lost.sent and not repeatable:
                        raise CommandInterrupted(
                            device,
                            operation,
                            f"the connection was lost and restored ({lost.cause}); the command is not sent "
                            "again (whether it took effect is unknown)",
                        ) from lost.__cause__
                    continue
                if isinstance(message, ErrorReply):
                    raise ControllerRefused(device, operation, message.code, message.text)
                return message.fields

    def _reset_twice(self, device: str, operation: str) -> DeviceDisconnected:
        return DeviceDisconnected(
            device, operation, "the controller reset twice in a row; check its power supply and cable"
        )

    def _notice_reset(self, boot: Boot | None) -> None:
        how = f"boot line, boot {boot.boot}" if boot else "new boot number after reopening"
        log.warning("%s: the controller reset (%s)", self.port, how)
        self.resets += 1
        self._needs_recovery = True
        for listener in list(self._listeners):
            listener.on_reset()

    def _recover(self, device: str, operation: str, deadline: float, timeout: float) -> None:
        """Identify the reset controller and let each device restore its state; clears ``_needs_recovery``."""
        try:
            identity = self._identify(device, operation, deadline, timeout, boot_ok=False)
            self._check_same(device, operation, identity)
            self.identity = identity
            for listener in list(self._listeners):
                for verb, *args in listener.restore_commands():
                    message = self._line.exchange(
                        device, operation, verb, tuple(args), deadline=deadline, timeout=timeout
                    )
                    if isinstance(message, ErrorReply):
                        what = f"{operation} (restoring {verb} {' '.join(args)} after a controller reset)"
                        raise ControllerRefused(device, what, message.code, message.text)
        except BootSeen:
            raise DeviceDisconnected(
                device, operation, "the controller reset again while being restored; check its power supply"
            ) from None
        except PortLost as lost:
            self._line.close()
            raise DeviceDisconnected(
                device, operation, f"connection to {self.port} lost after a controller reset: {lost.cause}"
            ) from lost.__cause__
        self._needs_recovery = False

    def _reconnect(self, device: str, operation: str, deadline: float, timeout: float, *, cause: str) -> None:
        """Reopen the port and identify the controller once; ``DeviceDisconnected`` if either fails."""
        self._line.close()
        try:
            self._line.open()
        except OPEN_ERRORS as exc:
            raise DeviceDisconnected(
                device, operation, f"connection to {self.port} lost ({cause}) and reopening it failed: {exc}"
            ) from exc
        try:
            identity = self._identify(device, operation, deadline, timeout, boot_ok=True)
        except (DeviceTimeout, PortLost, BootSeen) as exc:
            self._line.close()
            raise DeviceDisconnected(
                device,
                operation,
                f"connection to {self.port} lost ({cause}); reopened, but the controller did not identify "
                f"itself ({exc})",
            ) from None
        self._check_same(device, operation, identity)
        log.info("%s: reopened (%s)", self.port, cause)
        if self.identity is not None and identity.boot != self.identity.boot:
            self._notice_reset(None)  # it rebooted while the line was down; its boot line went nowhere
            self.identity = identity
            self._recover(device, operation, deadline, timeout)
        self.identity = identity

    def _check_same(self, device: str, operation: str, identity: Identity) -> None:
        known = self.identity
        if known is not None and (identity.model, identity.serial_number) != (
            known.model,
            known.serial_number,
        ):
            self._line.close()
            raise DeviceDisconnected(
                device,
                operation,
                f"a different controller answers on {self.port} ({identity.model} serial "
                f"{identity.serial_number}, not {known.model} serial {known.serial_number})",
            )

    def _identify(
        self, device: str, operation: str, deadline: float, timeout: float, *, boot_ok: bool
    ) -> Identity:
        try:
            fields = self._answer(device, operation, Verb.IDN, (), deadline=deadline, timeout=timeout)
        except BootSeen:
            if not boot_ok:
                raise
            # It started up as we asked (power-on, or a reopened line): ask once more.
            fields = self._answer(device, operation, Verb.IDN, (), deadline=deadline, timeout=timeout)
        if len(fields) != 4 or not fields[3].isdigit():
            raise DeviceError(device, operation, f"unexpected identify reply {' '.join(fields)!r}")
        return Identity(fields[0], fields[1], fields[2], int(fields[3]))

    def _answer(
        self,
        device: str,
        operation: str,
        verb: str,
        args: tuple[str, ...],
        *,
        deadline: float,
        timeout: float,
    ) -> tuple[str, ...]:
        message = self._line.exchange(device, operation, verb, args, deadline=deadline, timeout=timeout)
        if isinstance(message, ErrorReply):
            raise ControllerRefused(device, operation, message.code, message.text)
        return message.fields


def _capabilities(device: str, fields: tuple[str, ...]) -> Capabilities:
    try:
        max_power, max_points, min_us, max_us = fields
        return Capabilities(
            parse_float(max_power, what="max power"), int(max_points), int(min_us) / 1e6, int(max_us) / 1e6
        )
    except ValueError:
        raise DeviceError(device, "connect", f"unexpected capabilities reply {' '.join(fields)!r}") from None


# One link per port, shared by the galvo and the laser on it ----------------------------------------------

_LINKS: dict[str, ControllerLink] = {}
_LINKS_LOCK = threading.Lock()


def _same_port(a: str, b: str) -> bool:
    """Whether two port names are one device (``/dev/ttyUSB0`` and a ``/dev/serial/by-id`` link to it)."""
    if a == b:
        return True
    return not (is_url(a) or is_url(b)) and os.path.realpath(a) == os.path.realpath(b)


def acquire_link(port: str, baudrate: int, user: object) -> ControllerLink:
    """The link for ``port`` (made if none), with ``user`` counted; ``ValueError`` on a different baudrate."""
    with _LINKS_LOCK:
        link = next((link for name, link in _LINKS.items() if _same_port(name, port)), None)
        if link is None:
            link = _LINKS[port] = ControllerLink(port, baudrate)
        elif link.baudrate != baudrate:
            raise ValueError(
                f"{port} is already in use at {link.baudrate} baud; the galvo and the laser of one "
                f"controller must use the same baudrate (not {baudrate})"
            )
        link.users.add(id(user))
        return link


def release_link(link: ControllerLink, user: object) -> None:
    """Uncount ``user``; the last user's release closes the port."""
    with _LINKS_LOCK:
        link.users.discard(id(user))
        if link.users:
            return
        if _LINKS.get(link.port) is link:
            del _LINKS[link.port]
    link.close()
