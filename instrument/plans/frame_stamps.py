"""The numbering and the clock of a scan's frames, over all its sessions: ``frame_index``, ``timestamp``,
``session`` (docs/dataset.md's telemetry).

A session is one run of the scan (the first start, or one ``--resume``; a pause and its resume within a run
are the same session). ``frame_index`` counts the frames the scan took, in the order they arrived, from 0 at
its first start: a session continues from the largest ``frame_index`` already written + 1, so the written
frames' indices are unique, and a gap among one session's indices is frames taken and not kept (a block taken
again after a fault). ``timestamp`` is the exposure start in Unix time (s, UTC): the camera's own clock for
the intervals, placed on the host's clock when the session's first frame (or the first after the camera's
clock went back: a camera restarted) arrives, so timestamps of different sessions compare, and read late by
at most that frame's exposure and readout.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class SessionStart:
    """Where a session's telemetry continues: its ``session`` number (0 for the scan's first) and the
    ``frame_index`` of its first frame."""

    session: int = 0
    first_frame: int = 0


class FrameStamps:
    """Hands each frame of one session its ``frame_index`` and ``timestamp`` (see the module docstring).

    ``clock``: the host's time, Unix seconds (``time.time``; a test gives its own)."""

    def __init__(self, start: SessionStart, *, clock: Callable[[], float] = time.time) -> None:
        self.session = start.session
        self._next = start.first_frame
        self._clock = clock
        self._offset: float | None = None  # Unix time minus the camera's clock, s
        self._last_camera = -math.inf

    def stamp(self, camera_time: float) -> tuple[int, float]:
        """``(frame_index, timestamp)`` of the frame that has just arrived, whose exposure started at
        ``camera_time`` (s, the camera's clock); the next frame gets the next index."""
        if self._offset is None or camera_time < self._last_camera:
            self._offset = self._clock() - camera_time
        self._last_camera = camera_time
        index, self._next = self._next, self._next + 1
        return index, camera_time + self._offset
