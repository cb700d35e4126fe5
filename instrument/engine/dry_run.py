"""Dry-run a plan: walk its messages with no hardware, check each against the devices' limits, and time it.

The replies stand in for the devices: a move reads back its command, a grab returns a frame of
``frame_shape`` (zeros; the plan must have been built for that shape, a 1 x 1 frame keeps a dry run of a
paper-size scan fast), a waveform delivers every frame, the beam stays intact, and a block read back is
the one the plan wrote. The duration is a lower bound: the exposures (the larger of the exposure and the
camera's ``frame_interval_s`` per frame), the waveforms' dwell, and ``move_s`` per move; the device
Protocols carry no frame rate or slew speed of their own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..devices import Frame, FrameMetadata, TriggerMode
from ..limits import CameraLimits, GalvoLimits, LaserLimits
from . import messages as m
from .plan import Plan

#: At most this many problems are listed (a region off the galvo's range would list every point).
MAX_PROBLEMS = 20


@dataclass(frozen=True)
class DeviceLimits:
    """The limits a dry run checks messages against."""

    galvo: GalvoLimits
    camera: CameraLimits
    laser: LaserLimits


@dataclass(frozen=True)
class DryRun:
    """What a plan would do: ``seconds`` on the instrument (a lower bound), galvo ``moves`` (a waveform's
    points included), ``frames`` grabbed (dark frames included; ``dark_frames`` of them with the beam
    off), ``points`` the plan reports taken, ``writes`` (blocks and darks), and ``problems``: every
    message that the devices' limits would refuse, in words (at most ``MAX_PROBLEMS``)."""

    seconds: float
    moves: int
    frames: int
    dark_frames: int
    points: int
    writes: int
    problems: tuple[str, ...]


class _Walk:
    def __init__(
        self, limits: DeviceLimits, frame_shape: tuple[int, int, int], frame_interval_s: float, move_s: float
    ) -> None:
        self.limits = limits
        self.image = np.zeros(frame_shape, dtype=np.uint16)
        self.interval, self.move_s = frame_interval_s, move_s
        self.exposure, self.gain, self.beam = limits.camera.exposure_min, limits.camera.gain_min, False
        self.seconds = 0.0
        self.moves = self.frames = self.darks = self.points = self.writes = 0
        self.problems: list[str] = []
        self.written: dict[tuple[int, int, int], Any] = {}

    def problem(self, text: str) -> None:
        if len(self.problems) < MAX_PROBLEMS and text not in self.problems:
            self.problems.append(text)

    def frame(self, trigger: TriggerMode = TriggerMode.SOFTWARE) -> Frame:
        meta = FrameMetadata(self.frames, self.seconds, self.exposure, self.gain, 0.0, trigger)
        self.frames += 1
        self.darks += 0 if self.beam else 1
        self.seconds += max(self.exposure, self.interval)
        return Frame(self.image, meta)

    def reply(self, msg: m.Msg) -> Any:
        galvo, camera, laser = self.limits.galvo, self.limits.camera, self.limits.laser
        match msg:
            case m.Move(x=x, y=y, read_back=read_back):
                if not galvo.contains(x, y):
                    self.problem(
                        f"move to ({x}, {y}): outside the galvo's limits "
                        f"({galvo.x_min}..{galvo.x_max}, {galvo.y_min}..{galvo.y_max})"
                    )
                self.moves += 1
                self.seconds += self.move_s
                return (x, y) if read_back else None
            case m.SetExposure(seconds=t):
                if not camera.exposure_min <= t <= camera.exposure_max:
                    self.problem(
                        f"exposure {t:g} s: outside the camera's "
                        f"{camera.exposure_min:g}..{camera.exposure_max:g} s"
                    )
                self.exposure = t
                return t
            case m.SetGain(gain=g):
                if not camera.gain_min <= g <= camera.gain_max:
                    self.problem(f"gain {g:g}: outside the camera's {camera.gain_min:g}..{camera.gain_max:g}")
                self.gain = g
                return g
            case m.Grab():
                return m.Taken(self.frame(), 1)
            case m.Beam(on=on, power_w=power):
                if power is not None and power > laser.max_power:
                    self.problem(f"laser power {power:g} W: exceeds the laser's {laser.max_power:g} W")
                self.beam = on
                return laser.max_power if power is None else power
            case m.BeamIntact() | m.Undisturbed():
                return True
            case m.PlayWaveform(points=points, dwell_s=dwell):
                for x, y in points:
                    if not galvo.contains(int(x), int(y)):
                        self.problem(f"waveform point ({x}, {y}): outside the galvo's limits")
                self.moves += len(points)
                frames = {k: self.frame(TriggerMode.HARDWARE) for k in range(len(points))}
                self.seconds += max(
                    0.0, dwell * len(points) - sum(max(self.exposure, self.interval) for _ in points)
                )
                return frames
            case m.WriteBlock(exposure=e, bi=bi, bj=bj, frames=frames):
                self.writes += 1
                self.written[e, bi, bj] = frames
                return None
            case m.WriteDark():
                self.writes += 1
                return None
            case m.ReadBlock(exposure=e, bi=bi, bj=bj):
                if (e, bi, bj) not in self.written:
                    self.problem(f"read block ({bi}, {bj}) of exposure {e}: the plan has not written it")
                    return None
                return self.written[e, bi, bj]
            case m.Progress():
                self.points += 1
                return None
            case m.Checkpoint() | m.SetTrigger() | m.Fault() | m.Flush():
                return None
        raise TypeError(f"a dry run does not know the message {msg!r}")


def dry_run(
    plan: Plan[Any],
    limits: DeviceLimits,
    *,
    frame_shape: tuple[int, int, int] = (1, 1, 3),
    frame_interval_s: float = 0.0,
    move_s: float = 0.0,
) -> DryRun:
    """Walk ``plan`` with stand-in replies (the module docstring); nothing moves."""
    walk = _Walk(limits, frame_shape, frame_interval_s, move_s)
    gen = plan.messages
    reply: Any = None
    try:
        while True:
            reply = walk.reply(gen.send(reply))
    except StopIteration:
        pass
    finally:
        gen.close()
    return DryRun(
        seconds=walk.seconds,
        moves=walk.moves,
        frames=walk.frames,
        dark_frames=walk.darks,
        points=walk.points,
        writes=walk.writes,
        problems=tuple(walk.problems),
    )
