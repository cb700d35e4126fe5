"""The ``basler-camera`` plugin's options as ``BaslerSettings``, checked before anything opens."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from .discovery import Selector
from .pixel_formats import PixelFormat

#: pylon's default is 10 buffers; a sustained hardware-triggered scan at a few hundred frames/s wants more
#: in flight, so that a host busy writing a block does not make the camera wait (or drop) a frame.
DEFAULT_BUFFERS = 32


class Edge(StrEnum):
    """The edge of the trigger pulse that starts an exposure."""

    RISING = "rising"
    FALLING = "falling"

    @property
    def activation(self) -> str:
        """The camera's ``TriggerActivation`` entry."""
        return "RisingEdge" if self is Edge.RISING else "FallingEdge"


@dataclass(frozen=True)
class Roi:
    """The sensor region read out, pixels; None keeps the camera's current value."""

    width: int | None = None
    height: int | None = None
    offset_x: int | None = None
    offset_y: int | None = None


@dataclass(frozen=True)
class BaslerSettings:
    """Everything ``connect`` applies. ``None`` keeps what the camera has (its user set from pylon Viewer).

    Attributes
    ----------
    selector : Selector
        Which camera (serial number, user-defined name or index).
    pixel_format : PixelFormat or None
        The format to set.
    roi : Roi
        The region read out.
    exposure : float or None
        Seconds.
    gain : float or None
        Multiplier of the base sensitivity (1 = 0 dB).
    black_level : float or None
        The camera's ``BlackLevel``, in its own unit (DN at the format's depth on most models).
    trigger_line : str
        The input line (``Line1``) that the galvo controller's trigger output drives.
    trigger_edge : Edge
        Which edge of its pulse starts an exposure.
    buffers : int
        Frame buffers pylon keeps in flight (``MaxNumBuffer``).
    """

    selector: Selector = field(default_factory=Selector)
    pixel_format: PixelFormat | None = None
    roi: Roi = field(default_factory=Roi)
    exposure: float | None = None
    gain: float | None = None
    black_level: float | None = None
    trigger_line: str = "Line1"
    trigger_edge: Edge = Edge.RISING
    buffers: int = DEFAULT_BUFFERS
