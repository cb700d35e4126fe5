"""The three device interfaces every driver implements: ``Galvo``, ``Camera`` and ``Laser``.

They are structural ``Protocol``s (bluesky's style): a driver needs no base class, only these members.
Everything above them (scan runner, monitors, calibration, GUI) uses only these members, so the virtual
stage and real hardware cannot be told apart. Every call that talks to a device takes a ``timeout`` in
seconds and raises a ``DeviceError`` subclass (``instrument.errors``) that names the device.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from .limits import CameraLimits, GalvoLimits, LaserLimits

#: Timeout for ordinary device calls, seconds: long enough for a serial round trip, short enough to notice.
DEFAULT_TIMEOUT = 2.0


class TriggerMode(StrEnum):
    """How a camera starts an exposure."""

    SOFTWARE = "software"  # ``grab`` triggers the exposure and waits for it
    HARDWARE = "hardware"  # an external line (the galvo controller's trigger output) starts each exposure


@dataclass(frozen=True)
class FrameMetadata:
    """What the camera reports with each frame.

    Attributes
    ----------
    index : int
        Frame counter since ``connect``; with a hardware trigger, the pulse count since the trigger mode
        was set (so a waveform's k-th point is index k, and a gap is a lost frame).
    timestamp : float
        Start of the exposure, seconds on the device's monotonic clock (the simulator: 0 at ``connect``).
    exposure : float
        Exposure time actually used, seconds.
    gain : float
        Gain actually used (multiplier of the camera's base sensitivity).
    saturated_fraction : float
        Fraction of pixel samples (all channels) at the sensor's clip level, in [0, 1].
    trigger : TriggerMode
        How this exposure was started.
    extra : Mapping
        Driver-specific, JSON-compatible details (the simulator adds the galvo position it rendered at).
    """

    index: int
    timestamp: float
    exposure: float
    gain: float
    saturated_fraction: float
    trigger: TriggerMode = TriggerMode.SOFTWARE
    extra: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Frame:
    """One camera frame: ``image``, shape (H, W, C), unsigned (``bit_depth`` bits used), and its metadata."""

    image: NDArray[np.uint8] | NDArray[np.uint16]
    meta: FrameMetadata


@runtime_checkable
class Device(Protocol):
    """What every device has: a name, a connection, and a JSON-compatible description for datasets."""

    @property
    def name(self) -> str: ...

    @property
    def connected(self) -> bool: ...

    def connect(self, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        """Open the connection and identify the device; raises ``DeviceTimeout``/``DeviceDisconnected``."""

    def close(self) -> None:
        """Release the device; safe to call twice and on a device that never connected."""

    def describe(self) -> dict[str, Any]:
        """Model, serial number, firmware, settings: what a dataset records about this device."""


@runtime_checkable
class Galvo(Device, Protocol):
    """A 2-axis galvanometer scanner commanded in signed 16-bit units (``instrument.limits``)."""

    @property
    def limits(self) -> GalvoLimits: ...

    @property
    def supports_waveform(self) -> bool:
        """Whether ``arm_waveform``/``start_waveform`` (hardware-timed scanning) are available."""

    def move(self, x: int, y: int, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        """Start a move to ``(x, y)``; ``OutOfLimits`` (nothing sent) outside ``limits``."""

    def wait_settled(self, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        """Return once the mirrors have settled at the last target; ``DeviceTimeout`` otherwise."""

    def position(self, *, timeout: float = DEFAULT_TIMEOUT) -> tuple[int, int]:
        """The read-back position in command units (the encoder, not the target)."""

    def arm_waveform(
        self,
        points: NDArray[np.int32],
        *,
        dwell: float,
        trigger: bool = True,
        timeout: float = DEFAULT_TIMEOUT,
    ) -> None:
        """Load a hardware-timed waveform: ``points`` of shape (N, 2), ``dwell`` seconds per point, and
        whether to pulse the camera trigger output once per point after it settles."""

    def start_waveform(self, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        """Start playing the armed waveform; returns at once."""

    def wait_waveform(self, *, timeout: float) -> None:
        """Return when the waveform has finished; ``DeviceTimeout`` otherwise."""


@runtime_checkable
class Camera(Device, Protocol):
    """A camera that returns frames of shape ``shape`` with ``bit_depth``-bit samples."""

    @property
    def shape(self) -> tuple[int, int, int]:
        """(height, width, channels) of every frame."""

    @property
    def bit_depth(self) -> int: ...

    @property
    def limits(self) -> CameraLimits: ...

    @property
    def exposure(self) -> float:
        """The current exposure time, seconds."""

    @property
    def gain(self) -> float: ...

    @property
    def trigger_mode(self) -> TriggerMode: ...

    def set_exposure(self, seconds: float, *, timeout: float = DEFAULT_TIMEOUT) -> float:
        """Set the exposure; returns the value the camera actually uses."""

    def set_gain(self, gain: float, *, timeout: float = DEFAULT_TIMEOUT) -> float:
        """Set the gain; returns the value the camera actually uses."""

    def set_trigger(self, mode: TriggerMode, *, timeout: float = DEFAULT_TIMEOUT) -> None: ...

    def grab(self, *, timeout: float = DEFAULT_TIMEOUT) -> Frame:
        """Software trigger: expose now and return the frame. Hardware trigger: return the next triggered
        frame. ``DeviceTimeout`` when none arrives in time."""


@runtime_checkable
class Laser(Device, Protocol):
    """A laser with switchable emission, settable power and a safety interlock."""

    @property
    def limits(self) -> LaserLimits: ...

    @property
    def enabled(self) -> bool: ...

    @property
    def power(self) -> float:
        """The set output power, watts."""

    def set_power(self, watts: float, *, timeout: float = DEFAULT_TIMEOUT) -> float: ...

    def set_enabled(self, on: bool, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        """Switch emission; ``CommandRefused`` when turning on with the interlock open."""

    def interlock_closed(self, *, timeout: float = DEFAULT_TIMEOUT) -> bool:
        """Whether the safety interlock (the sphere closed) permits emission."""
