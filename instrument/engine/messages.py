"""The steps a plan asks the engine for: small frozen dataclasses, one per thing a device or the dataset does.

A plan is a generator that yields these and receives each one's reply (``Plan`` in ``plan.py``); the engine
(``engine.py``) executes them, and alone decides how: retries, pauses on a fault, the laser's state around
a pause, the journal. The reply of each message is in its docstring. Units: galvo command units, seconds,
watts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..devices import Frame, TriggerMode


@dataclass(frozen=True)
class Checkpoint:
    """A point where the run may pause or stop (between scan points, never inside a bracket). Reply: None."""


@dataclass(frozen=True)
class Move:
    """Move the galvo to command ``(x, y)`` and wait until it settles (``settle_timeout_s``; None: the
    driver's own default). Reply: the read-back position ``(x, y)``, or None when ``read_back`` is False
    (a step that needs no telemetry saves the round trip)."""

    x: int
    y: int
    settle_timeout_s: float | None = None
    read_back: bool = True


@dataclass(frozen=True)
class SetExposure:
    """Set the camera's exposure, s. Reply: the exposure the camera took, s."""

    seconds: float


@dataclass(frozen=True)
class SetGain:
    """Set the camera's gain (skipped when it already has it). Reply: the gain it took."""

    gain: float


@dataclass(frozen=True)
class SetTrigger:
    """Set the camera's trigger mode. Reply: None."""

    mode: TriggerMode


@dataclass(frozen=True)
class Grab:
    """Trigger and read one frame (``timeout_s``; None: the driver's default). ``label`` names the action
    in a pause's reason. Reply: ``Taken`` (the frame and the grabs it took)."""

    timeout_s: float | None = None
    label: str = "grab"


@dataclass(frozen=True)
class Taken:
    """The reply to ``Grab``: the frame, and how many grabs it took (1 + frames lost and taken again)."""

    frame: Frame
    attempts: int


@dataclass(frozen=True)
class Beam:
    """The beam the plan wants: on at ``power_w`` (None: the laser's present power), or off. The engine
    keeps it: after a pause it restores it, and on every exit it switches the laser off. A beam already
    on is not switched on again (only its power set, when given). Reply: the power the laser took, W (its
    present power when off)."""

    on: bool
    power_w: float | None = None


@dataclass(frozen=True)
class BeamIntact:
    """Whether the frames taken since the last ``BeamIntact`` or ``Beam(on=True)`` (a block's) can be
    kept: the laser is on now (its interlock closed, asked of the device) and no device fault paused the
    run meanwhile (a reset controller, a camera that came back, may have lost their state). A beam found
    off pauses the run for it (``what`` names the frames in the reason). Reply: bool, False when the frames
    must be taken again (after the operator has resumed)."""

    what: str = "the frames"


@dataclass(frozen=True)
class Undisturbed:
    """Whether no device fault paused the run since the laser was last switched (on or off) or this was
    last asked: dark frames are kept only then (a camera that came back may have its default exposure).
    Reply: bool, False when the frames must be taken again (the run was resumed by then)."""


@dataclass(frozen=True)
class PlayWaveform:
    """Hardware-timed block: arm the galvo with ``points`` (N, 2) at ``dwell_s`` each, the camera on its
    hardware trigger, start, and read frames until one times out (``grab_timeout_s``), then wait for the
    waveform's end. ``label`` names it in a pause's reason. Reply: ``dict[int, Frame]`` of the frames that
    arrived, by their point's index."""

    points: NDArray[np.int32]
    dwell_s: float
    grab_timeout_s: float
    settle_timeout_s: float
    label: str = "play the waveform"


@dataclass(frozen=True)
class Fault:
    """Pause for a fault that the plan itself found (``device``: which of the instrument's devices;
    ``what``: the action). The reply comes once the operator has resumed (None); an abort meanwhile stops
    the plan."""

    device: Literal["galvo", "camera", "laser"]
    what: str
    message: str


@dataclass(frozen=True)
class WriteBlock:
    """Write one block of raw frames and its telemetry durably, then journal it. The write goes on behind
    the plan (the reply comes once it is handed over; ``Flush`` waits for it): ``frames`` and
    ``telemetry`` must not change after this. Reply: None."""

    exposure: int
    bi: int
    bj: int
    frames: NDArray[Any]
    telemetry: dict[str, NDArray[Any]]


@dataclass(frozen=True)
class WriteDark:
    """Write the dark frames (D, H, W, C) of one exposure durably, then journal them; behind the plan, as
    ``WriteBlock``. Reply: None."""

    exposure: int
    frames: NDArray[Any]


@dataclass(frozen=True)
class Flush:
    """Wait until every write handed over (``WriteBlock``, ``WriteDark``) is durable and journaled (a
    failed one pauses the run and is written again on resume). Reply: None."""


@dataclass(frozen=True)
class ReadBlock:
    """Read back one block of raw frames the run has written (a plan that decides from its data).
    Reply: ndarray, shape (rows, cols, H, W, C)."""

    exposure: int
    bi: int
    bj: int


@dataclass(frozen=True)
class Progress:
    """One scan point (``pixel``: exposure, row, col) is taken: the engine counts it and reports it with
    the frame, its quick ``L_avg`` (DN/s, per channel) and the grabs beyond the first. Reply: None."""

    frame: Frame
    pixel: tuple[int, int, int]
    l_avg: tuple[float, ...]
    retakes: int = 0


Msg = (
    Checkpoint
    | Move
    | SetExposure
    | SetGain
    | SetTrigger
    | Grab
    | Beam
    | BeamIntact
    | Undisturbed
    | PlayWaveform
    | Fault
    | WriteBlock
    | WriteDark
    | Flush
    | ReadBlock
    | Progress
)
