"""The serial line to one galvo controller over pyserial: framed commands out, the reply to each one back.

``SerialLine.exchange`` sends one command and waits for the reply that carries its sequence number. The line's
own faults are handled here (docs/serial-protocol.md, "Driver behaviour"):

- a malformed reply (bad checksum, noise, a line that never ends) or a controller's "bad checksum" is answered
  by sending the same line once more: the controller repeats its reply without executing the command twice;
- a reply whose sequence number is not the command's (a late reply to an earlier command) is discarded.

A boot line (the controller reset) raises ``BootSeen`` and a failing port ``PortLost``: what to do about them
(identify the controller again, restore it, reopen the port) is the business of ``connection.ControllerLink``,
which owns one ``SerialLine`` and serialises its use. This is the only module that touches pyserial.
"""

from __future__ import annotations

import logging
import time

import serial  # type: ignore[import-untyped]

from dualstage.instrument.errors import DeviceTimeout

from .protocol import (
    MAX_LINE,
    SEQ_MODULUS,
    Boot,
    Command,
    ErrorCode,
    ErrorReply,
    ProtocolError,
    Reply,
    parse_reply,
)

log = logging.getLogger(__name__)

#: pyserial's read timeout, seconds: how often a wait for a reply looks at its deadline.
POLL = 0.01
#: What ``SerialLine.open`` raises when the port cannot be opened.
OPEN_ERRORS: tuple[type[Exception], ...] = (serial.SerialException, OSError, ValueError)


class BootSeen(Exception):
    """A boot line arrived: the controller reset."""

    def __init__(self, boot: Boot) -> None:
        super().__init__(f"boot line (boot {boot.boot})")
        self.boot = boot


class PortLost(Exception):
    """The port failed (or is closed): ``cause`` says how; ``sent`` whether the command may have gone out."""

    def __init__(self, cause: str, *, sent: bool) -> None:
        super().__init__(cause)
        self.cause = cause
        self.sent = sent  # whether the command may have reached the controller


def is_url(port: str) -> bool:
    """Whether ``port`` is a pyserial URL (``socket://...``, ``loop://``) rather than a device file."""
    return "://" in port


class SerialLine:
    """The port of one controller and what has been read from it. Not thread-safe: its owner holds a lock."""

    def __init__(self, port: str, baudrate: int) -> None:
        self.port = port
        self.baudrate = baudrate
        self._serial: serial.Serial | None = None
        self._rx = bytearray()
        self._seq = 0

    @property
    def is_open(self) -> bool:
        return self._serial is not None

    def open(self) -> None:
        """Open the port; raises one of ``OPEN_ERRORS`` if it cannot be opened."""
        # A device file is locked (flock) against a second process driving the same mirrors.
        lock = {} if is_url(self.port) else {"exclusive": True}
        self._serial = serial.serial_for_url(
            self.port, baudrate=self.baudrate, timeout=POLL, write_timeout=1.0, **lock
        )
        self._rx.clear()

    def close(self) -> None:
        """Close the port (no-op when closed); a failure to close is only logged."""
        port, self._serial = self._serial, None
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError) as exc:
                log.debug("closing %s: %s", self.port, exc)

    def exchange(
        self,
        device: str,
        operation: str,
        verb: str,
        args: tuple[str, ...],
        *,
        deadline: float,
        timeout: float,
    ) -> Reply | ErrorReply:
        """Send one command and wait for the reply carrying its sequence number.

        Raises ``BootSeen`` on a boot line, ``PortLost`` when the port fails, ``DeviceTimeout`` at
        ``deadline``.
        """
        self._seq = (self._seq + 1) % SEQ_MODULUS
        seq = self._seq
        line = Command(seq, verb, args).encode()
        self._write(line, sent=False)
        resent = False
        malformed = 0
        while True:
            raw = self._read_line(deadline)
            if raw is None:
                noise = (
                    f" ({malformed} malformed repl{'ies' if malformed > 1 else 'y'} discarded)"
                    if malformed
                    else ""
                )
                raise DeviceTimeout(device, operation, f"no valid reply within {timeout:g} s{noise}")
            try:
                message = parse_reply(raw)
            except ProtocolError as exc:
                malformed += 1
                log.debug("%s: discarding malformed line %r: %s", self.port, raw, exc)
                if not resent:  # same line again: the controller repeats its reply, never the action
                    resent = True
                    self._write(line, sent=True)
                continue
            if isinstance(message, Boot):
                raise BootSeen(message)
            if message.seq != seq:
                log.debug("%s: discarding reply to command %s (waiting for %d)", self.port, message.seq, seq)
                continue
            if isinstance(message, ErrorReply) and message.code == ErrorCode.BAD_CHECKSUM and not resent:
                resent = True  # the command was damaged on the way: it did not run
                self._write(line, sent=True)
                continue
            return message

    def drain(self) -> Boot | None:
        """Read what arrived unasked: discard stale replies and noise; return the last boot line, if any."""
        self._read_available(block=False)
        boot = None
        while (line := self._next_line()) is not None:
            try:
                message = parse_reply(line)
            except ProtocolError:
                log.debug("%s: discarding malformed line %r", self.port, line)
                continue
            if isinstance(message, Boot):
                boot = message
            else:
                log.debug("%s: discarding late reply to command %s", self.port, message.seq)
        return boot

    def _write(self, line: bytes, *, sent: bool) -> None:
        if self._serial is None:
            raise PortLost("the port is closed", sent=sent)
        try:
            self._serial.write(line)
        except (serial.SerialException, OSError) as exc:
            raise PortLost(str(exc), sent=sent) from exc

    def _read_available(self, *, block: bool) -> None:
        if self._serial is None:
            raise PortLost("the port is closed", sent=True)
        try:
            waiting = self._serial.in_waiting
            if waiting or block:
                self._rx += self._serial.read(waiting or 1)
        except (serial.SerialException, OSError) as exc:
            raise PortLost(str(exc), sent=True) from exc

    def _next_line(self) -> bytes | None:
        """The next complete non-empty line from what has been read, else None."""
        while (end := self._rx.find(b"\n")) >= 0:
            line = bytes(self._rx[:end]).rstrip(b"\r")
            del self._rx[: end + 1]
            if line:
                return line
        if len(self._rx) > MAX_LINE:  # noise that never ends a line: hand it on as one malformed line
            line = bytes(self._rx)
            self._rx.clear()
            return line
        return None

    def _read_line(self, deadline: float) -> bytes | None:
        while True:
            line = self._next_line()
            if line is not None:
                return line
            if time.monotonic() >= deadline:
                return None
            self._read_available(block=True)
