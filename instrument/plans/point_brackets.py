"""A bracket of exposures at each of a list of galvo commands, as a plan: what the benchmarks scan.

``dualstage bench simulate`` times the virtual stage through it and ``dualstage bench process`` takes its
source frames with it; both run it on the engine like any scan (the beam off at the end, device errors
retried), with no dataset. Each frame is reported as ``Progress`` at pixel ``(exposure, k // cols,
k % cols)`` for the k-th command.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..engine import messages as m
from ..engine.plan import Messages, Plan

#: One point's frames (E, H, W, C) and the exposures the camera took (E,), seconds.
Bracket = tuple[NDArray[Any], NDArray[np.float64]]


def point_brackets(
    commands: Sequence[tuple[int, int]],
    exposures: Sequence[float],
    *,
    power_w: float | None = None,
    keep: bool = True,
    cols: int | None = None,
) -> Plan[list[Bracket]]:
    """The plan: at each galvo command (x, y), a frame at every exposure (s) with the beam on at
    ``power_w`` (None: the laser's present power). Its result: the brackets, in order (empty unless
    ``keep``: a benchmark that only times the frames keeps none). ``cols``: commands per row of the
    pixels the progress reports (default: all in one row)."""
    per_row = cols or max(len(commands), 1)
    total = len(commands) * len(exposures)
    return Plan("point brackets", _brackets(commands, exposures, power_w, keep, per_row), points_total=total)


def _brackets(
    commands: Sequence[tuple[int, int]],
    exposures: Sequence[float],
    power_w: float | None,
    keep: bool,
    cols: int,
) -> Messages[list[Bracket]]:
    yield m.Beam(on=True, power_w=power_w)
    out: list[Bracket] = []
    for k, (x, y) in enumerate(commands):
        yield m.Checkpoint()
        yield m.Move(int(x), int(y), read_back=False)
        frames, times = [], []
        for e, t in enumerate(exposures):
            times.append((yield m.SetExposure(t)))
            taken: m.Taken = yield m.Grab()
            frames.append(taken.frame.image)
            yield m.Progress(taken.frame, (e, k // cols, k % cols), (), taken.attempts - 1)
        if keep:
            out.append((np.stack(frames), np.asarray(times, dtype=np.float64)))
    return out
