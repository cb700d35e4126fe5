"""Errors a device raises: each names the device and what failed, so an operator can act on the message.

All are ``DeviceError``; the subclass says what kind of failure it was (``kind``), which the scan runner uses
to decide between retrying (timeouts), pausing for the operator (disconnected, refused) and rejecting a plan
before anything moves (out of limits).
"""

from __future__ import annotations


class DeviceError(RuntimeError):
    """A device failed to do what it was asked.

    Parameters
    ----------
    device : str
        The device's name as the operator knows it (``"virtual galvo"``, ``"serial galvo on /dev/ttyUSB0"``).
    operation : str
        What was being done (``"move to (120, -40)"``, ``"grab"``).
    reason : str
        What went wrong, in words.
    """

    kind = "failed"

    def __init__(self, device: str, operation: str, reason: str) -> None:
        self.device = device
        self.operation = operation
        self.reason = reason
        super().__init__(f"{device}: {operation}: {reason}")


class DeviceTimeout(DeviceError):
    """The device did not answer, or did not finish, within the call's timeout."""

    kind = "timeout"


class DeviceDisconnected(DeviceError):
    """The device is not connected, or the connection was lost and could not be restored."""

    kind = "disconnected"


class CommandRefused(DeviceError):
    """The device answered but refused the command (error reply, open interlock, unsupported setting)."""

    kind = "refused"


class OutOfLimits(DeviceError):
    """A requested value lies outside the device's limits; nothing was sent to the hardware."""

    kind = "out of limits"
