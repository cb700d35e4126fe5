"""What a stopped ``process`` leaves to continue from: the blocks it finished and their summaries.

Besides the field, ``field/`` holds ``blocks_done`` ((nbr, nbc) bool, one per block of scan pixels) and
``block_summary`` ((R, C, len(SUMMARY)) float64, chunked by block), written in the main thread as each
block's task returns (the task has stored its chunk of the field by then), and ``field.attrs["partial"]``:
the fingerprint of what the field is being made from (the recipe: calibration, gain, laser power; the raw
frames' shape; the software's version) and its dtype. A later ``process`` whose fingerprint and dtype
match continues with the blocks not done; anything else (another calibration or version, a float16
overflow that needs float32) starts over. ``process`` writes the field's finished attributes last
(``dataset_info.field_state``): until then the field is "interrupted" and nothing reads it.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
import zarr
from numpy.typing import NDArray

from .dataset import Dataset
from .dataset_arrays import WRITE_ALL, checksummed
from .field_kernel import SUMMARY, FieldRecipe
from .plugin import package_version

PARTIAL = "partial"


def fingerprint(dataset: Dataset, recipe: FieldRecipe) -> str:
    """What the field is made from, as a short hash: the recipe and the raw frames' layout."""
    layout = dataset.layout
    parts = (
        recipe.calibration,
        recipe.gain,
        recipe.power_w,
        tuple(dataset.frames.shape),
        layout.block,
        package_version(),  # blocks of two versions of the kernel are not one field
    )
    text = "|".join(str(part) for part in parts)
    return hashlib.sha256(text.encode()).hexdigest()[:32]


@dataclass
class BlockRecord:
    """The blocks of one field being made: which are done, and their per-pixel summaries."""

    group: Any  # zarr.Group field/
    block: tuple[int, int]

    @property
    def done(self) -> NDArray[np.bool_]:
        """(nbr, nbc) bool: the blocks stored."""
        return np.asarray(self.group["blocks_done"][:], dtype=bool)

    def mark(self, i: int, j: int, summary: NDArray[np.float64]) -> None:
        """Block (i, j) is stored; ``summary`` (br', bc', S) is its per-pixel summary."""
        br, bc = self.block
        rows, cols = summary.shape[:2]
        summaries = self.group["block_summary"].with_config(WRITE_ALL)  # zeros too: a missing one is damage
        summaries[i * br : i * br + rows, j * bc : j * bc + cols] = summary
        self.group["blocks_done"][i, j] = True

    def summary(self) -> NDArray[np.float64]:
        """(R, C, S): every block's summary (zeros where not done)."""
        return np.asarray(self.group["block_summary"][:], dtype=np.float64)


def resumable(dataset: Dataset, mark: str, dtype: str) -> BlockRecord | None:
    """The record of an unfinished field made from ``mark`` as ``dtype``, or None (start over)."""
    root = zarr.open_group(os.fspath(dataset.path), mode="r")
    if "field" not in root:
        return None
    field: Any = root["field"]
    partial = field.attrs.get(PARTIAL)
    if "units" in field.attrs or not isinstance(partial, dict):
        return None  # finished (a new run starts over) or made by a version without a record
    if partial.get("fingerprint") != mark or partial.get("dtype") != dtype:
        return None
    if "blocks_done" not in field or "block_summary" not in field:
        return None
    return record_of(dataset)


def record_of(dataset: Dataset) -> BlockRecord:
    group = zarr.open_group(os.fspath(dataset.path), mode="r+")["field"]
    return BlockRecord(group, tuple(int(b) for b in dataset.layout.block))  # type: ignore[arg-type]


def create_record(group: Any, dataset: Dataset, mark: str, dtype: str) -> None:
    """Add the empty record to a new ``field/`` group."""
    layout = dataset.layout
    nbr, nbc = layout.blocks
    br, bc = (int(b) for b in layout.block)
    group.create_array(
        "blocks_done",
        shape=(nbr, nbc),
        chunks=(nbr, nbc),
        dtype=bool,
        fill_value=False,
        compressors=checksummed(),
    )
    group.create_array(
        "block_summary",
        shape=(layout.rows, layout.cols, len(SUMMARY)),
        chunks=(br, bc, len(SUMMARY)),
        dtype="float64",
        fill_value=0.0,
        compressors=checksummed(),
    )
    group.attrs[PARTIAL] = {"fingerprint": mark, "dtype": dtype}
