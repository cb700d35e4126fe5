"""Which monitor the main window redraws on each display tick: one per tick, so no paint carries two.

The fisheye gets most ticks; the progress image and the bounce-light numbers every ``RECORD_EVERY``-th;
one of the bounce-light plots (``PLOT_ORDER``, in turn) every ``CURVES_EVERY``-th. Each redraw costs
5-15 ms of the GUI thread; together they would stall the event loop past its 50 ms budget
(docs/desktop-application.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

DISPLAY_INTERVAL_MS = 50  # 20 frames/s on the fisheye monitor: enough to aim by, cheap enough not to stall
RECORD_EVERY = 5  # display ticks per redraw of the progress image and the bounce-light numbers: 4 a second
CURVES_EVERY = (
    5  # display ticks per redraw of one bounce-light plot (the four take 10-14 ms): each once a second
)
PLOT_ORDER = ("bounce", "saturated", "fps", "dropped")


@dataclass(frozen=True)
class Tick:
    """What one display tick redraws: the newest ``frame``, the scan ``record`` (progress image and
    numbers), or the ``curves`` of one ``plot``."""

    kind: Literal["frame", "record", "curves"]
    plot: str | None = None


class DisplaySchedule:
    """The ticks in order (see the module docstring)."""

    def __init__(self) -> None:
        self.ticks = 0

    def next(self) -> Tick:
        self.ticks += 1
        if self.ticks % CURVES_EVERY == CURVES_EVERY // 2:
            return Tick("curves", PLOT_ORDER[(self.ticks // CURVES_EVERY) % len(PLOT_ORDER)])
        if self.ticks % RECORD_EVERY == 0:
            return Tick("record")
        return Tick("frame")
