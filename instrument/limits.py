"""Limits, units and safety checks shared by real and simulated drivers (never in the transport).

Galvo positions are signed 16-bit command units (``-32768 .. 32767``), the units every galvo controller
takes; the mapping to angles and rays is calibration's business (``processing`` and the laser frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import OutOfLimits


def _number(device: str, operation: str, name: str, value: object) -> float:
    """``value`` as a float, or ``OutOfLimits`` saying it is not a number (never a bare TypeError)."""
    if isinstance(value, bool):
        raise OutOfLimits(device, operation, f"{name} must be a number, got {value!r}")
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise OutOfLimits(device, operation, f"{name} must be a number, got {value!r}") from None


#: The range of a signed 16-bit galvo command.
COMMAND_MIN = -32768
COMMAND_MAX = 32767


@dataclass(frozen=True)
class GalvoLimits:
    """Soft limits of a 2-axis galvo in command units, inclusive on both ends."""

    x_min: int = COMMAND_MIN
    x_max: int = COMMAND_MAX
    y_min: int = COMMAND_MIN
    y_max: int = COMMAND_MAX

    def __post_init__(self) -> None:
        for name in ("x_min", "x_max", "y_min", "y_max"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, int)
                or not COMMAND_MIN <= value <= COMMAND_MAX
            ):
                raise ValueError(f"galvo limits: {name} must be an integer in [{COMMAND_MIN}, {COMMAND_MAX}]")
        if self.x_min > self.x_max or self.y_min > self.y_max:
            raise ValueError("galvo limits: each minimum must not exceed its maximum")

    def contains(self, x: int, y: int) -> bool:
        """Whether the command ``(x, y)`` is inside the limits."""
        return self.x_min <= x <= self.x_max and self.y_min <= y <= self.y_max

    def check(self, device: str, x: int, y: int) -> tuple[int, int]:
        """Return ``(x, y)`` as ints, or raise ``OutOfLimits`` naming the axis and the limit."""
        for axis, value in (("x", x), ("y", y)):
            number = _number(device, f"move to ({x}, {y})", axis, value)
            if not number.is_integer():
                raise OutOfLimits(device, f"move to ({x}, {y})", f"{axis} must be a whole command unit")
        xi, yi = int(x), int(y)
        if not self.x_min <= xi <= self.x_max:
            raise OutOfLimits(device, f"move to ({xi}, {yi})", f"x outside [{self.x_min}, {self.x_max}]")
        if not self.y_min <= yi <= self.y_max:
            raise OutOfLimits(device, f"move to ({xi}, {yi})", f"y outside [{self.y_min}, {self.y_max}]")
        return xi, yi


@dataclass(frozen=True)
class LaserLimits:
    """The laser's allowed output power, watts."""

    max_power: float

    def check(self, device: str, watts: float) -> float:
        """Return ``watts`` as a float, or raise ``OutOfLimits``."""
        value = _number(device, f"set power {watts!r} W", "power", watts)
        if not math.isfinite(value) or not 0.0 <= value <= self.max_power:
            raise OutOfLimits(device, f"set power {watts!r} W", f"power must be in [0, {self.max_power}] W")
        return value


@dataclass(frozen=True)
class CameraLimits:
    """The camera's exposure (seconds) and gain (multiplier of its base sensitivity) ranges."""

    exposure_min: float
    exposure_max: float
    gain_min: float = 1.0
    gain_max: float = 1.0

    def check_exposure(self, device: str, seconds: float) -> float:
        value = _number(device, f"set exposure {seconds!r} s", "exposure", seconds)
        if not math.isfinite(value) or not self.exposure_min <= value <= self.exposure_max:
            raise OutOfLimits(
                device,
                f"set exposure {seconds!r} s",
                f"exposure must be in [{self.exposure_min:g}, {self.exposure_max:g}] s",
            )
        return value

    def check_gain(self, device: str, gain: float) -> float:
        value = _number(device, f"set gain {gain!r}", "gain", gain)
        if not math.isfinite(value) or not self.gain_min <= value <= self.gain_max:
            raise OutOfLimits(
                device, f"set gain {gain!r}", f"gain must be in [{self.gain_min:g}, {self.gain_max:g}]"
            )
        return value
