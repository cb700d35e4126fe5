"""What the engine reports to its listener: one ``RunEvent`` per change of state and per frame taken."""

from __future__ import annotations

from dataclasses import dataclass

from ..devices import Frame
from .states import Reason, RunState


@dataclass(frozen=True)
class RunEvent:
    """A progress report.

    ``state`` and ``reason`` are what code decides on; ``message`` is for people. ``points_done`` of
    ``points_total`` scan points are taken, at ``frames_per_second`` (the last 64 frames; 0 before two),
    ``eta_s`` seconds left at that rate (None when unknown). A frame's event (reason ``PROGRESS``) has the
    ``frame``, its ``pixel`` (exposure, row, col), quick ``l_avg`` (DN/s per channel), ``saturated``
    fraction and ``retakes`` (grabs beyond the first: frames lost and taken again).
    """

    state: RunState
    reason: Reason
    points_done: int
    points_total: int
    frames_per_second: float
    eta_s: float | None
    l_avg: tuple[float, ...] | None = None
    saturated: float | None = None
    message: str = ""
    frame: Frame | None = None
    pixel: tuple[int, int, int] | None = None
    retakes: int = 0
