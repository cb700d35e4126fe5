"""The shape of a dataset's raw data: exposures, scan pixels, frames, and the blocks they are stored in.

A block of ``br x bc`` scan pixels of one exposure is one storage chunk of ``raw/frames`` and of every
telemetry array (docs/dataset.md), written and journaled as a unit. Edge blocks are smaller when the block
does not divide the grid.

Choosing the block: a block is made durable (compressed, written, fsync'ed) before its journal line, and
never several blocks per fsync, so a bigger block spreads the fixed cost of a block (nine files and their
directories fsync'ed, one journal line) over more frames; a smaller one loses less on a crash and costs
less memory (the runner holds a block of frames, the writer its compressed copy). At 384 x 384 RGB,
``DEFAULT_BLOCK`` = 8 x 8 is a 28 MB (8-bit) or 57 MB (16-bit) chunk; 4 x 4 blocks write about half as many
frames per second (``dualstage bench ingest``, docs/dataset.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from dualstage.processing.errors import InputError

#: Scan pixels (rows, columns) per block unless a plan says otherwise; see the module docstring.
DEFAULT_BLOCK = (8, 8)

DTYPES = ("uint8", "uint16")
BRACKETS = ("pass", "point")


def _positive_int(name: str, value: object, *, minimum: int = 1) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise InputError(f"layout.{name}: expected an integer >= {minimum}, got {value!r}")


@dataclass(frozen=True, kw_only=True)
class Layout:
    """What ``raw/`` holds; stored as the group attribute ``layout`` (docs/dataset.md).

    ``exposure_times`` (seconds, one per exposure of the bracket); ``bracket`` ``"pass"`` (the whole grid
    once per exposure) or ``"point"`` (every exposure at a point before moving on).
    """

    exposures: int
    rows: int
    cols: int
    height: int
    width: int
    channels: int = 3
    block: tuple[int, int] = DEFAULT_BLOCK
    dark_frames: int = 0
    exposure_times: tuple[float, ...]
    dtype: str = "uint16"
    bracket: str = "pass"

    def __post_init__(self) -> None:
        for name in ("exposures", "rows", "cols", "height", "width"):
            _positive_int(name, getattr(self, name))
        if self.channels != 3:
            raise InputError(f"layout.channels: frames are RGB, expected 3, got {self.channels!r}")
        block = tuple(self.block) if isinstance(self.block, list | tuple) else None
        if block is None or len(block) != 2:
            raise InputError(f"layout.block: expected [rows, cols] of a block, got {self.block!r}")
        for value in block:
            _positive_int("block", value)
        object.__setattr__(self, "block", block)
        _positive_int("dark_frames", self.dark_frames, minimum=0)
        try:
            times = tuple(float(t) for t in self.exposure_times)
        except (TypeError, ValueError):
            raise InputError(
                f"layout.exposure_times: expected seconds, got {self.exposure_times!r}"
            ) from None
        if len(times) != self.exposures or not all(math.isfinite(t) and t > 0 for t in times):
            raise InputError(
                f"layout.exposure_times: expected {self.exposures} positive seconds (one per exposure), "
                f"got {list(times)}"
            )
        object.__setattr__(self, "exposure_times", times)
        if self.dtype not in DTYPES:
            raise InputError(f"layout.dtype: expected one of {', '.join(DTYPES)}, got {self.dtype!r}")
        if self.bracket not in BRACKETS:
            raise InputError(f"layout.bracket: expected one of {', '.join(BRACKETS)}, got {self.bracket!r}")

    # --- geometry ----------------------------------------------------------------------------------
    @property
    def blocks(self) -> tuple[int, int]:
        """Blocks down and across, ``(nbr, nbc)``; edge blocks may be smaller than ``block``."""
        return math.ceil(self.rows / self.block[0]), math.ceil(self.cols / self.block[1])

    def block_slices(self, bi: int, bj: int) -> tuple[slice, slice]:
        """Rows and columns of scan pixels in block ``(bi, bj)``."""
        nbr, nbc = self.blocks
        if not (0 <= bi < nbr and 0 <= bj < nbc):
            raise ValueError(f"block ({bi}, {bj}) is outside the {nbr} x {nbc} blocks of this layout")
        br, bc = self.block
        return (
            slice(bi * br, min((bi + 1) * br, self.rows)),
            slice(bj * bc, min((bj + 1) * bc, self.cols)),
        )

    def block_shape(self, bi: int, bj: int) -> tuple[int, int]:
        """Scan pixels ``(rb, cb)`` in block ``(bi, bj)``."""
        rows, cols = self.block_slices(bi, bj)
        return rows.stop - rows.start, cols.stop - cols.start

    @property
    def frame_shape(self) -> tuple[int, int, int]:
        return self.height, self.width, self.channels

    @property
    def frame_nbytes(self) -> int:
        """Bytes of one raw frame, uncompressed."""
        return self.height * self.width * self.channels * (1 if self.dtype == "uint8" else 2)

    @property
    def frame_count(self) -> int:
        """Raw frames in a complete scan, dark frames not counted."""
        return self.exposures * self.rows * self.cols

    @property
    def raw_nbytes(self) -> int:
        """Bytes of all raw frames and dark frames, uncompressed."""
        return (self.frame_count + self.exposures * self.dark_frames) * self.frame_nbytes

    # --- the group attribute -----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible form, the ``layout`` attribute of docs/dataset.md."""
        return {
            "exposures": self.exposures,
            "rows": self.rows,
            "cols": self.cols,
            "height": self.height,
            "width": self.width,
            "channels": self.channels,
            "block": list(self.block),
            "dark_frames": self.dark_frames,
            "exposure_times": list(self.exposure_times),
            "dtype": self.dtype,
            "bracket": self.bracket,
        }

    @classmethod
    def from_dict(cls, data: object, *, source: str = "layout") -> Layout:
        """Validate ``data``; ``InputError`` naming ``source`` and the field."""
        if not isinstance(data, dict):
            raise InputError(f"{source}: expected a mapping, got {type(data).__name__}")
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise InputError(f"{source}.{unknown[0]}: unknown field")
        try:
            return cls(**data)
        except TypeError as exc:  # a required field is missing
            missing = [
                n for n in ("exposures", "rows", "cols", "height", "width", "exposure_times") if n not in data
            ]
            raise InputError(f"{source}.{missing[0] if missing else '?'}: missing ({exc})") from None
        except InputError as exc:
            raise InputError(f"{source}{str(exc).removeprefix('layout')}") from None


def done_from_events(
    events: list[dict[str, Any]], layout: Layout, *, source: str
) -> tuple[set[tuple[int, int, int]], set[int]]:
    """Blocks ``(exposure, bi, bj)`` and dark exposures that ``block`` and ``dark`` events mark written,
    less those a later ``invalidated`` event (``dualstage verify --repair``: a damaged chunk) took back.

    An event that names a block or exposure outside the layout is not this dataset's: ``InputError``.
    """
    nbr, nbc = layout.blocks
    blocks: set[tuple[int, int, int]] = set()
    darks: set[int] = set()
    for event in events:
        kind = event["event"]
        if kind not in ("block", "dark", "invalidated"):
            continue
        dark = kind == "dark" or (kind == "invalidated" and event.get("dark") is True)
        exposure = event.get("exposure")
        block = [0, 0] if dark else event.get("block")
        if not (
            isinstance(exposure, int)
            and 0 <= exposure < layout.exposures
            and isinstance(block, list)
            and len(block) == 2
            and isinstance(bi := block[0], int)
            and isinstance(bj := block[1], int)
            and 0 <= bi < nbr
            and 0 <= bj < nbc
        ):
            raise InputError(f"{source}: a {kind!r} event names no block of this dataset: {event}")
        if kind == "invalidated" and dark:
            darks.discard(exposure)
        elif kind == "invalidated":
            blocks.discard((exposure, bi, bj))
        elif kind == "block":
            blocks.add((exposure, bi, bj))
        else:
            darks.add(exposure)
    return blocks, darks
