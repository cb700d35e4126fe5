"""The engine's progress event of one frame, as the GUI's models receive them (a helper, not a test)."""

from __future__ import annotations

import numpy as np

from dualstage.instrument.devices import Frame, FrameMetadata
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.states import Reason, RunState


def frame_event(
    pixel: tuple[int, int, int], exposure: float, value: float, *, saturated: float = 0.0, retakes: int = 0
) -> RunEvent:
    """A 4 x 4 frame of exposure ``exposure`` s at ``pixel`` (exposure index, row, col) whose quick L_avg
    is ``value`` DN/s (black level 10 DN)."""
    image = np.full((4, 4, 3), 10 + value * exposure, dtype=np.float64).astype(np.uint16)
    meta = FrameMetadata(index=0, timestamp=0.0, exposure=exposure, gain=1.0, saturated_fraction=saturated)
    return RunEvent(
        state=RunState.RUNNING,
        reason=Reason.PROGRESS,
        points_done=1,
        points_total=8,
        frames_per_second=5.0,
        eta_s=1.0,
        l_avg=(value, value, value),
        saturated=saturated,
        frame=Frame(image, meta),
        pixel=pixel,
        retakes=retakes,
    )
