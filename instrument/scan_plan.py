"""A scan plan: what to scan, in which order, with which exposures. Plain data, checked before anything moves.

Loaded from TOML (or built in code), validated by pydantic with messages naming the field. Scan pixel
(row i, col j) of an R x C grid is the galvo command at the centre of its cell in the region:
``x_j = x_min + (j + 1/2) (x_max - x_min) / C`` and ``y_i = y_max - (i + 1/2) (y_max - y_min) / R``
(row 0 at the top, as the virtual camera sees it), rounded to whole command units.

The grid is cut into blocks of ``block`` scan pixels (one storage chunk each, docs/dataset.md). Blocks are
visited row of blocks by row of blocks, left to right (``serpentine``: every other row right to left), and
the pixels inside a block in the same manner. ``bracket = "pass"`` scans the whole grid once per exposure,
as the paper does; ``"point"`` takes the whole bracket at every point. Pauses take effect between points,
never inside a bracket.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from .limits import COMMAND_MAX, COMMAND_MIN, CameraLimits, GalvoLimits, LaserLimits
from .units import format_duration
from .validation import read_settings, validated

Command = Annotated[int, Field(ge=COMMAND_MIN, le=COMMAND_MAX)]
UNKNOWN_FIELD = "unknown field (see docs/operator-guide.md for the plan's fields)"


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Region(_Section):
    """The scanned rectangle in galvo command units (inclusive outer edges of the cells)."""

    x_min: Command = -12000
    x_max: Command = 12000
    y_min: Command = -12000
    y_max: Command = 12000

    @model_validator(mode="after")
    def _ordered(self) -> Region:
        if self.x_min >= self.x_max:
            raise ValueError("x_min must be below x_max")
        if self.y_min >= self.y_max:
            raise ValueError("y_min must be below y_max")
        return self


class ScanPlan(_Section):
    """Everything a scan does; see the module docstring and docs/operator-guide.md."""

    rows: Annotated[int, Field(ge=1, le=4096)] = 32
    cols: Annotated[int, Field(ge=1, le=4096)] = 32
    region: Region = Region()
    order: Literal["raster", "serpentine"] = "serpentine"
    exposures: tuple[Annotated[float, Field(gt=0.0, le=60.0)], ...] = (2e-7, 0.0005, 0.004, 0.032)
    bracket: Literal["pass", "point"] = "pass"
    laser_power_w: Annotated[float, Field(gt=0.0)] = 0.005
    gain: Annotated[float, Field(ge=1.0)] = 1.0
    dark_frames: Annotated[int, Field(ge=0, le=64)] = 2
    trigger: Literal["software", "hardware"] = "software"
    block: tuple[Annotated[int, Field(ge=1, le=64)], Annotated[int, Field(ge=1, le=64)]] = (8, 8)
    retries: Annotated[int, Field(ge=0, le=100)] = 3
    settle_timeout_s: Annotated[float, Field(gt=0.0, le=60.0)] = 1.0
    grab_timeout_s: Annotated[float, Field(gt=0.0, le=120.0)] = 2.0

    @model_validator(mode="after")
    def _consistent(self) -> ScanPlan:
        if not self.exposures:
            raise ValueError("exposures: give at least one exposure time")
        if self.trigger == "hardware" and self.bracket != "pass":
            raise ValueError("trigger: hardware timing needs bracket = 'pass' (one exposure per waveform)")
        if (self.region.x_max - self.region.x_min) < self.cols or (
            self.region.y_max - self.region.y_min
        ) < self.rows:
            raise ValueError("region: smaller than one command unit per scan pixel")
        return self

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")

    # --- geometry ---------------------------------------------------------------------------------
    def commands(self) -> NDArray[np.int32]:
        """Galvo command of every scan pixel, shape (rows, cols, 2), (x, y) in command units."""
        r = self.region
        cols = r.x_min + (np.arange(self.cols) + 0.5) * (r.x_max - r.x_min) / self.cols
        rows = r.y_max - (np.arange(self.rows) + 0.5) * (r.y_max - r.y_min) / self.rows
        x, y = np.meshgrid(np.rint(cols), np.rint(rows))
        return np.stack([x, y], axis=-1).astype(np.int32)

    @property
    def blocks(self) -> tuple[int, int]:
        """Number of blocks down and across (edge blocks may be smaller)."""
        return math.ceil(self.rows / self.block[0]), math.ceil(self.cols / self.block[1])

    def block_slices(self, bi: int, bj: int) -> tuple[slice, slice]:
        br, bc = self.block
        return slice(bi * br, min((bi + 1) * br, self.rows)), slice(bj * bc, min((bj + 1) * bc, self.cols))

    def block_order(self) -> list[tuple[int, int]]:
        """Blocks in scan order."""
        nbr, nbc = self.blocks
        return [
            (bi, bj) for bi in range(nbr) for bj in _line(nbc, self.order == "serpentine" and bi % 2 == 1)
        ]

    def pixel_order(self, bi: int, bj: int) -> list[tuple[int, int]]:
        """Scan pixels (row, col) of block (bi, bj) in scan order."""
        rows, cols = self.block_slices(bi, bj)
        out: list[tuple[int, int]] = []
        for k, i in enumerate(range(rows.start, rows.stop)):
            reverse = self.order == "serpentine" and k % 2 == 1
            out.extend((i, j) for j in _line_range(cols.start, cols.stop, reverse))
        return out

    # --- checks before anything moves -------------------------------------------------------------
    def problems(
        self,
        *,
        galvo: GalvoLimits | None = None,
        camera: CameraLimits | None = None,
        laser: LaserLimits | None = None,
    ) -> list[str]:
        """Everything that would stop this plan on an instrument with these limits (empty: it can run)."""
        out = []
        r = self.region
        if galvo is not None and not (galvo.contains(r.x_min, r.y_min) and galvo.contains(r.x_max, r.y_max)):
            out.append(
                f"region: ({r.x_min}..{r.x_max}, {r.y_min}..{r.y_max}) leaves the galvo limits "
                f"({galvo.x_min}..{galvo.x_max}, {galvo.y_min}..{galvo.y_max})"
            )
        if camera is not None:
            for k, t in enumerate(self.exposures):
                if not camera.exposure_min <= t <= camera.exposure_max:
                    out.append(
                        f"exposures[{k}]: {t:g} s is outside the camera's "
                        f"{camera.exposure_min:g}..{camera.exposure_max:g} s"
                    )
            if not camera.gain_min <= self.gain <= camera.gain_max:
                out.append(
                    f"gain: {self.gain:g} is outside the camera's {camera.gain_min:g}..{camera.gain_max:g}"
                )
        if laser is not None and self.laser_power_w > laser.max_power:
            out.append(f"laser_power_w: {self.laser_power_w:g} W exceeds the laser's {laser.max_power:g} W")
        return out

    def estimate(
        self,
        *,
        frame_shape: tuple[int, int, int],
        bytes_per_sample: int,
        frame_interval_s: float,
        move_s: float,
    ) -> Estimate:
        """Duration and size of the scan on a camera of ``frame_shape`` (H, W, C) that needs at least
        ``frame_interval_s`` between frames, with ``move_s`` per galvo move and settle."""
        points = self.rows * self.cols
        frames = points * len(self.exposures)
        darks = self.dark_frames * len(self.exposures)
        frame_time = sum(max(t, frame_interval_s) for t in self.exposures)
        moves = points * (len(self.exposures) if self.bracket == "pass" else 1)
        seconds = points * frame_time + moves * move_s + self.dark_frames * frame_time
        size = (frames + darks) * int(np.prod(frame_shape)) * bytes_per_sample
        return Estimate(points=points, frames=frames + darks, seconds=seconds, raw_bytes=size, darks=darks)


@dataclass(frozen=True)
class Estimate:
    """What a plan costs: scan points, frames (darks included), seconds on the instrument, raw bytes, and
    how many of the frames are dark frames (the progress of a scan counts the others)."""

    points: int
    frames: int
    seconds: float
    raw_bytes: int
    darks: int = 0
    problems: tuple[str, ...] = ()  # what a dry run found the devices' limits would refuse

    def describe(self) -> str:
        # the words of the scan's progress (app/models/scan_status.py): scan frames, dark frames beside
        dark = f" (+ {self.darks} dark)" if self.darks else ""
        return (
            f"{self.points} points, {self.frames - self.darks} scan frames{dark}, "
            f"at least {format_duration(self.seconds)} of exposures, {self.raw_bytes / 1e9:.2f} GB raw"
        )


def _line(n: int, reverse: bool) -> Iterator[int]:
    return iter(range(n - 1, -1, -1) if reverse else range(n))


def _line_range(start: int, stop: int, reverse: bool) -> Iterator[int]:
    return iter(range(stop - 1, start - 1, -1) if reverse else range(start, stop))


def plan_from_dict(data: dict[str, Any], *, source: str = "scan plan") -> ScanPlan:
    """Validate ``data``; ``InputError`` naming ``source`` and the field."""
    return validated(ScanPlan, data, source, unknown=UNKNOWN_FIELD)


def load_plan(path: str | Path, overrides: dict[str, Any] | None = None) -> ScanPlan:
    """Read a TOML plan, apply ``overrides`` (top-level fields), validate."""
    file = Path(path)
    data = read_settings(file)
    data.update(overrides or {})
    return plan_from_dict(data, source=str(file))
