"""The calibration's acquisitions as plans: what each step asks of the rig, with no fitting in them.

Every frame comes through a ``FrameTaker``: a checkpoint (so a cancel stops the step at its next frame),
the grab, the wizard's live view (``on_frame``), and, for ``linear``, the camera's linearisation (raw DN
for a linear camera; an 8-bit camera's codes through its response). The fits that turn these frames into
a calibration are in ``calibration_procedure.py``; the plans only decide from their frames where the rig
needs it (the sphere step lowers the laser power until the spot no longer clips).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from dualstage.processing.laser_spot import SpotFit, find_laser_spot

from ..calibration_steps import CalibrationSettings
from ..engine import messages as m
from ..engine.plan import Messages
from ..response_sweep import Requests

FloatArray = NDArray[np.float64]
R = TypeVar("R")


@dataclass(frozen=True)
class FrameTaker:
    """How a step's frames are taken: ``on_frame`` sees each raw frame (H, W, 3); ``linear`` turns one
    into linear values (float, (H, W, 3))."""

    linear: Callable[[NDArray[Any]], NDArray[Any]]
    on_frame: Callable[[NDArray[Any]], None] | None = None

    def raw(self) -> Messages[NDArray[Any]]:
        """One raw frame at the camera's present settings."""
        yield m.Checkpoint()
        taken: m.Taken = yield m.Grab()
        if self.on_frame is not None:
            self.on_frame(taken.frame.image)
        return taken.frame.image

    def raw_at(self, exposure: float) -> Messages[NDArray[Any]]:
        yield m.SetExposure(exposure)
        return (yield from self.raw())

    def linear_frame(self) -> Messages[FloatArray]:
        return np.asarray(self.linear((yield from self.raw())), dtype=np.float64)

    def mean(self, exposure: float, frames: int) -> Messages[FloatArray]:
        """The mean of ``frames`` linear frames at ``exposure`` s."""
        yield m.SetExposure(exposure)
        stack = []
        for _ in range(frames):
            stack.append((yield from self.linear_frame()))
        return np.asarray(np.mean(stack, axis=0), dtype=np.float64)


def light_the_wall(settings: CalibrationSettings) -> Messages[None]:
    """The beam on, resting on the wall far from the laser port: the sphere evenly lit."""
    yield m.Beam(on=True)
    yield m.Move(*settings.lit_command, read_back=False)


def dark_frames(settings: CalibrationSettings, take: FrameTaker) -> Messages[NDArray[Any]]:
    """Laser off, ``settings.dark_frames`` raw frames (D, H, W, 3) at the lit exposure."""
    yield m.Beam(on=False)
    yield m.SetExposure(settings.lit_exposure_s)
    frames = []
    for _ in range(settings.dark_frames):
        frames.append((yield from take.raw()))
    return np.stack(frames)


def lit_frame(settings: CalibrationSettings, take: FrameTaker) -> Messages[FloatArray]:
    """The evenly lit sphere: the mean of ``settings.lit_frames`` linear frames (H, W, 3)."""
    yield from light_the_wall(settings)
    return (yield from take.mean(settings.lit_exposure_s, settings.lit_frames))


def answered(requests: Requests[R], take: FrameTaker) -> Messages[R]:
    """Answer a sweep's requests for frames at given exposures with raw frames of the camera."""
    try:
        exposure = next(requests)
        while True:
            exposure = requests.send((yield from take.raw_at(exposure)))
    except StopIteration as stop:
        result: R = stop.value
        return result


def lit_sweep(settings: CalibrationSettings, requests: Requests[R], take: FrameTaker) -> Messages[R]:
    """The evenly lit sphere at the exposures a sweep asks for (the response step)."""
    yield from light_the_wall(settings)
    return (yield from answered(requests, take))


@dataclass(frozen=True)
class SpotGrid:
    """The laser-frame step's frames: the commands (N, 2) whose spot was found and its (row, col), and
    the brightest value of every frame (H, W, 3): all spots in one picture."""

    commands: list[tuple[int, int]]
    rows: list[float]
    cols: list[float]
    brightest: FloatArray | None


def spot_grid(  # noqa: PLR0917 - the step's settings, each named at the call
    commands: NDArray[np.int64],
    exposure: float,
    power_w: float | None,
    take: FrameTaker,
    valid: NDArray[np.bool_],
    black: float,
) -> Messages[SpotGrid]:
    """A frame at each galvo command (N, 2), its laser spot found on the ``valid`` wall."""
    yield m.Beam(on=True, power_w=power_w)
    yield m.SetExposure(exposure)
    found: list[tuple[int, int]] = []
    rows: list[float] = []
    cols: list[float] = []
    brightest: FloatArray | None = None
    for x, y in commands:
        yield m.Move(int(x), int(y), read_back=False)
        frame = (yield from take.linear_frame()) - black
        brightest = frame if brightest is None else np.maximum(brightest, frame)
        spot = find_laser_spot(frame, valid=valid)
        if spot is not None:
            found.append((int(x), int(y)))
            rows.append(spot.row)
            cols.append(spot.col)
    return SpotGrid(found, rows, cols, brightest)


@dataclass(frozen=True)
class SphereFrames:
    """The sphere step's frames: the laser ``power_w`` they were taken at, the short ``probe`` frame
    (H, W, 3, black subtracted) and its ``spot``, two ``long`` frames (2, H, W, 3, black subtracted) at
    ``t_long`` s, and an HDR ``bracket`` of raw frames (K, H, W, 3) at ``times`` s."""

    power_w: float
    probe: FloatArray
    spot: SpotFit
    t_long: float
    long: FloatArray
    bracket: NDArray[Any]
    times: list[float]


def sphere_frames(  # noqa: PLR0917 - the step's settings, each named at the call
    settings: CalibrationSettings,
    take: FrameTaker,
    wall: NDArray[np.bool_],
    black: float,
    clip: float,
    exposure_limits: tuple[float, float],
) -> Messages[SphereFrames]:
    """The evenly lit empty sphere: the power lowered until the spot does not clip at the shortest
    exposure, then long frames for the vignetting and a bracket whose short frames hold the spot."""
    shortest, longest = exposure_limits
    yield from light_the_wall(settings)
    power = yield m.Beam(on=True)
    for _ in range(8):  # the spot must not clip at the shortest exposure: lower the power until it does not
        probe = (yield from take.mean(shortest, 1)) - black
        if probe.max() < 0.6 * clip:
            break
        power = yield m.Beam(on=True, power_w=power / 2)
    else:
        raise ValueError("sphere: the laser spot clips at the shortest exposure even at 1/256 of the power")
    spot = find_laser_spot(probe, valid=wall)
    if spot is None:
        raise ValueError(
            f"sphere: no laser spot on the wall with the beam resting at command {settings.lit_command}: "
            "something in the sphere is in the beam, or the beam does not reach the wall; take the object "
            "out, close the sphere, check that the laser is on, and run the step again"
        )
    t_short = max(shortest, shortest * 0.5 * clip / float(probe.max()))
    floor = float(np.median(((yield from take.mean(1e-4, 1)) - black)[wall], axis=0).max())
    t_long = min(longest, 1e-4 * 0.45 * clip / max(floor, 1e-9))
    long = []
    for _ in range(2):
        long.append((yield from take.mean(t_long, 1)) - black)
    times = [t_short] * 8 + [math.sqrt(t_short * t_long), t_long]
    bracket = []
    for t in times:
        bracket.append((yield from take.raw_at(t)))
    return SphereFrames(float(power), probe, spot, t_long, np.stack(long), np.stack(bracket), times)
