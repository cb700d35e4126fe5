"""The raster scan as a plan: dark frames, then every block of the ``ScanPlan`` not yet on disk.

Bracket order ``pass``: one pass over the blocks per exposure (the camera keeps its exposure for a whole
pass); ``point``: every exposure at each point before the beam moves on. A block's frames and telemetry
are collected in memory and written (``WriteBlock``) once all are in, so an abort or a crash loses at most
the block being acquired; which blocks are done is read from the dataset when the plan starts, so the same
plan both starts and resumes a scan. With ``trigger = "hardware"`` a block is one waveform with a trigger
per point (``PlayWaveform``); frames lost on the way are taken again by software. If the beam went off
during a block (an interlock opened, the controller reset) or a device fault paused it, none of its frames
is written: the run pauses for the fault and the block is taken again whole once the operator resumes.
Every frame is numbered and timed over the whole scan, with its session (``frame_stamps.py``).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..dataset_layout import Layout
from ..devices import Frame, TriggerMode
from ..engine import messages as m
from ..engine.plan import Messages, Plan
from ..scan_plan import ScanPlan
from .frame_stamps import FrameStamps, SessionStart

Block = tuple[int, int, int]  # (exposure, bi, bj)


class QuickLevel:
    """The quick ``L_avg`` of a raw frame, DN/s: the solid-angle mean over the image circle of
    ``(raw - black) / t``, no fill, no flat field (``weights``: (H * W,), summing to 1 over the sphere)."""

    def __init__(self, weights: NDArray[np.float32], black_dn: float) -> None:
        self.weights = weights
        self.black = np.float32(black_dn)

    def __call__(self, frame: Frame) -> NDArray[np.float32]:
        values = frame.image.reshape(-1, frame.image.shape[-1]).astype(np.float32) - self.black
        return np.asarray(self.weights @ values / np.float32(frame.meta.exposure), dtype=np.float32)


def block_size(plan: ScanPlan, bi: int, bj: int) -> int:
    """Scan points in block (bi, bj)."""
    rows, cols = plan.block_slices(bi, bj)
    return int((rows.stop - rows.start) * (cols.stop - cols.start))


def raster_scan(
    plan: ScanPlan,
    layout: Layout,
    level: QuickLevel,
    *,
    done_blocks: Iterable[Block] = (),
    done_darks: Iterable[int] = (),
    session: SessionStart = SessionStart(),  # noqa: B008 - frozen, so one shared default is safe
) -> Plan[None]:
    """The plan of a raster scan (see the module docstring) that skips ``done_blocks`` and ``done_darks``.
    ``layout``: the dataset's frames (shape, dtype); ``level``: the telemetry's quick ``L_avg``;
    ``session``: this session's number and first ``frame_index`` (``frame_audit.session_start``)."""
    done, darks = set(done_blocks), set(done_darks)
    total = plan.rows * plan.cols * len(plan.exposures)
    already = sum(block_size(plan, bi, bj) for _, bi, bj in done)
    return Plan(
        "raster scan",
        _Raster(plan, layout, level, FrameStamps(session)).scan(done, darks),
        points_total=total,
        points_done=already,
        resuming=bool(done or darks),
    )


class _BlockBuffer:
    """One block's frames and telemetry per exposure, filled point by point, written when complete."""

    def __init__(self, plan: ScanPlan, layout: Layout, bi: int, bj: int, exposures: list[int]) -> None:
        self.rows, self.cols = plan.block_slices(bi, bj)
        shape = (self.rows.stop - self.rows.start, self.cols.stop - self.cols.start)
        frame = (layout.height, layout.width, layout.channels)
        self.frames = {e: np.zeros((*shape, *frame), dtype=layout.dtype) for e in exposures}
        self.telemetry = {e: empty_telemetry(shape) for e in exposures}

    def store(  # noqa: PLR0917 - one frame's worth of values, each named at the call
        self,
        e: int,
        pixel: tuple[int, int],
        frame: Frame,
        command: tuple[int, int],
        readback: tuple[int, int],
        attempts: int,
        l_avg: NDArray[np.float32],
        stamp: tuple[int, float, int],
    ) -> None:
        """Keep one frame; ``stamp``: its ``(frame_index, timestamp, session)`` (``FrameStamps``)."""
        at = (pixel[0] - self.rows.start, pixel[1] - self.cols.start)
        self.frames[e][at] = frame.image
        meta, telemetry = frame.meta, self.telemetry[e]
        telemetry["command"][at] = command
        telemetry["readback"][at] = readback
        telemetry["frame_index"][at], telemetry["timestamp"][at], telemetry["session"][at] = stamp
        telemetry["exposure"][at] = meta.exposure
        telemetry["saturated"][at] = meta.saturated_fraction
        telemetry["l_avg"][at] = l_avg
        telemetry["attempts"][at] = attempts


def acquire_block(
    plan: ScanPlan,
    layout: Layout,
    level: QuickLevel,
    block: tuple[int, int],
    exposures: list[int],
    *,
    stamps: FrameStamps | None = None,
) -> Messages[None]:
    """Take and write block ``(bi, bj)`` of ``plan`` at ``exposures`` (a sub-plan for plans that choose
    their own blocks, a feedback scan's); the beam must be on (``Beam``). ``stamps`` numbers the frames
    (one for all the blocks of a session; None: a new one from frame 0 of session 0)."""
    stamper = stamps if stamps is not None else FrameStamps(SessionStart())
    yield from _Raster(plan, layout, level, stamper).block(*block, exposures)


@dataclass(frozen=True)
class _Raster:
    """What every part of the raster plan needs: the plan, the frames' layout, the quick level, and the
    session's frame numbering."""

    plan: ScanPlan
    layout: Layout
    level: QuickLevel
    stamps: FrameStamps

    @cached_property
    def commands(self) -> NDArray[np.int32]:
        """The galvo command (x, y) of every scan pixel, (rows, cols, 2)."""
        return self.plan.commands()

    def scan(self, done: set[Block], darks: set[int]) -> Messages[None]:
        plan = self.plan
        exposures = range(len(plan.exposures))
        yield m.Beam(on=True, power_w=plan.laser_power_w)
        if plan.bracket == "pass":
            for e in exposures:
                yield from self.darks(e, darks)
                for bi, bj in plan.block_order():
                    if (e, bi, bj) not in done:
                        yield from self.block(bi, bj, [e])
            return
        for e in exposures:
            yield from self.darks(e, darks)
        for bi, bj in plan.block_order():
            todo = [e for e in exposures if (e, bi, bj) not in done]
            if todo:
                yield from self.block(bi, bj, todo)

    def set_exposure(self, e: int) -> Messages[None]:
        yield m.SetExposure(self.plan.exposures[e])
        yield m.SetGain(self.plan.gain)

    def darks(self, e: int, done: set[int]) -> Messages[None]:
        plan = self.plan
        if plan.dark_frames == 0 or e in done:
            return
        yield m.Checkpoint()
        yield m.Beam(on=False)
        while True:
            yield from self.set_exposure(e)
            frames = []
            for _ in range(plan.dark_frames):
                taken: m.Taken = yield m.Grab(plan.grab_timeout_s, label="grab a dark frame")
                frames.append(taken.frame.image)
            if (yield m.Undisturbed()):
                break
            # a device fault paused the stack (a camera back with its defaults): taken again, whole
        yield m.WriteDark(e, np.stack(frames))
        yield m.Beam(on=True, power_w=plan.laser_power_w)

    def block(self, bi: int, bj: int, exposures: list[int]) -> Messages[None]:
        plan = self.plan
        buffer = _BlockBuffer(plan, self.layout, bi, bj, exposures)
        if plan.trigger == "hardware":
            yield from self.hardware_block(buffer, bi, bj, exposures[0])
        else:
            commands = self.commands
            if len(exposures) == 1:
                yield from self.set_exposure(exposures[0])
            for i, j in plan.pixel_order(bi, bj):
                yield m.Checkpoint()
                x, y = (int(v) for v in commands[i, j])
                readback = yield m.Move(x, y, plan.settle_timeout_s)
                for e in exposures:
                    if len(exposures) > 1:
                        yield from self.set_exposure(e)
                    taken = yield m.Grab(plan.grab_timeout_s)
                    yield from self.taken(buffer, e, (i, j), (x, y), readback, taken)
        if not (yield m.BeamIntact(f"block ({bi}, {bj})")):
            # The beam went off during the block (an interlock opened, the controller reset), or a device
            # fault paused it: its frames may be dark or wrong, so none is written; the engine has paused
            # for it, and once the operator has resumed the block is taken again whole.
            yield from self.block(bi, bj, exposures)
            return
        for e in exposures:
            yield m.WriteBlock(e, bi, bj, buffer.frames[e], buffer.telemetry[e])

    def hardware_block(self, buffer: _BlockBuffer, bi: int, bj: int, e: int) -> Messages[None]:
        """One waveform over the block's points with a trigger each; lost frames re-acquired by software."""
        plan = self.plan
        commands = self.commands
        pixels = plan.pixel_order(bi, bj)
        points = np.array([commands[i, j] for i, j in pixels], dtype=np.int32)
        yield m.Checkpoint()
        yield from self.set_exposure(e)
        dwell = 1.25 * plan.exposures[e] + 1e-3  # the exposure, and room for the camera to be ready again
        play = m.PlayWaveform(
            points,
            dwell,
            plan.grab_timeout_s,
            plan.settle_timeout_s,
            label=f"play the waveform of block ({bi}, {bj})",
        )
        got: dict[int, Frame] = yield play
        # Numbered in the order they arrived: the waveform's first, then those taken again.
        stamps = {k: self.stamps.stamp(got[k].meta.timestamp) for k in sorted(got)}
        yield m.SetTrigger(TriggerMode.SOFTWARE)
        for k, (i, j) in enumerate(pixels):
            x, y = (int(v) for v in points[k])
            if k in got:
                taken, readback = m.Taken(got[k], 1), (x, y)
            else:  # lost on the way: take it again by software
                yield m.Checkpoint()
                readback = yield m.Move(x, y, plan.settle_timeout_s)
                again: m.Taken = yield m.Grab(plan.grab_timeout_s)
                taken = m.Taken(again.frame, again.attempts + 1)
            yield from self.taken(buffer, e, (i, j), (x, y), readback, taken, stamps.get(k))

    def taken(  # noqa: PLR0917 - one frame's worth of values, each named at the call
        self,
        buffer: _BlockBuffer,
        e: int,
        pixel: tuple[int, int],
        command: tuple[int, int],
        readback: tuple[int, int],
        taken: m.Taken,
        stamp: tuple[int, float] | None = None,
    ) -> Messages[None]:
        """Keep a frame that has arrived (``stamp``: its number and time if given them already)."""
        index, timestamp = stamp if stamp is not None else self.stamps.stamp(taken.frame.meta.timestamp)
        l_avg = self.level(taken.frame)
        at = (index, timestamp, self.stamps.session)
        buffer.store(e, pixel, taken.frame, command, readback, taken.attempts, l_avg, at)
        yield m.Progress(taken.frame, (e, *pixel), tuple(float(v) for v in l_avg), taken.attempts - 1)


def empty_telemetry(shape: tuple[int, int]) -> dict[str, NDArray[Any]]:
    """Zeroed per-point telemetry arrays of a block of ``shape`` (rows, cols)."""
    return {
        "command": np.zeros((*shape, 2), dtype=np.int32),
        "readback": np.zeros((*shape, 2), dtype=np.int32),
        "timestamp": np.zeros(shape, dtype=np.float64),
        "exposure": np.zeros(shape, dtype=np.float32),
        "saturated": np.zeros(shape, dtype=np.float32),
        "l_avg": np.zeros((*shape, 3), dtype=np.float32),
        "frame_index": np.zeros(shape, dtype=np.int64),
        "attempts": np.zeros(shape, dtype=np.int16),
        "session": np.full(shape, -1, dtype=np.int16),
    }
