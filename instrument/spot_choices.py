"""The names of the background and delta-path choices of a relit image (``spot_lighting``), importable
without numpy's weight: the command line lists them in its help."""

from __future__ import annotations

from typing import Literal

Background = Literal["sharp", "blurred", "none"]
BackgroundAt = Literal["infinity", "wall"]
Delta = Literal["sharp", "seen", "blurred"]
BACKGROUNDS: tuple[Background, ...] = ("sharp", "blurred", "none")
BACKGROUND_AT: tuple[BackgroundAt, ...] = ("infinity", "wall")
DELTAS: tuple[Delta, ...] = ("sharp", "seen", "blurred")
