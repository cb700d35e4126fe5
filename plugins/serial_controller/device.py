"""``SerialDevice``: what the galvo (``galvo.py``) and the laser (``laser.py``) of one controller share.

The port and its ``connection.ControllerLink`` (one per port, shared by both devices), ``connect`` and
``close``, the controller's identity and capabilities, a call's ``timeout`` (seconds; the device's
``timeout``, the plugin option, when a call is given none) and sending one request on the link.
"""

from __future__ import annotations

import math
from typing import Any

from dualstage.instrument.errors import DeviceDisconnected

from .connection import Capabilities, ControllerLink, Identity, acquire_link, release_link
from .protocol import PROTOCOL_VERSION, Verb

#: Timeout of the best-effort commands ``close`` sends (laser off, waveform stop), seconds.
CLOSE_TIMEOUT = 0.5


class SerialDevice:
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
