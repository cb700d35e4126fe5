"""What a dataset's journal says is done, and the summary ``dualstage info`` prints."""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
from collections import Counter
from pathlib import Path
from typing import Any

import zarr

from dualstage.processing.errors import InputError

from .dataset import Dataset

#: Missing blocks listed by name in the summary; the rest are counted.
MISSING_LISTED = 8


def journal_summary(events: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts by event, the first start, the last event, and every pause and error with its time."""
    counts = Counter(event["event"] for event in events)
    start = next((e for e in events if e["event"] == "start"), None)
    return {
        "events": dict(counts),
        "started": start.get("time") if start else None,
        "sessions": counts["start"] + counts["resume"],
        "last": events[-1] if events else None,
        "pauses": [
            {"time": e.get("time"), "reason": e.get("reason")} for e in events if e["event"] == "pause"
        ],
        "errors": [
            {"time": e.get("time"), "message": e.get("message")} for e in events if e["event"] == "error"
        ],
    }


def calibration_summary(calibration: dict[str, Any]) -> dict[str, Any]:
    """The calibration's version, sections, image circle and camera constants (the rest is in the file)."""
    fisheye = calibration.get("fisheye") or {}
    camera = calibration.get("camera") or {}
    return {
        "version": calibration.get("version"),
        "sections": sorted(k for k, v in calibration.items() if isinstance(v, dict)),
        "fisheye": {
            k: fisheye[k] for k in ("width", "height", "cx", "cy", "radius", "roll_deg") if k in fisheye
        },
        "camera": {k: camera[k] for k in ("bit_depth", "black_level_dn") if k in camera},
    }


def disk_bytes(path: os.PathLike[str] | str) -> int:
    """Bytes of every file under ``path`` (0 when it does not exist)."""
    total = 0
    for directory, _, files in os.walk(path):
        for name in files:
            with contextlib.suppress(FileNotFoundError):  # a chunk being replaced as we walk
                total += (Path(directory) / name).stat().st_size
    return total


def dataset_info(dataset: Dataset) -> dict[str, Any]:
    """Everything about ``dataset`` as JSON-compatible data: what ``dualstage info --json`` prints."""
    layout = dataset.layout
    events = dataset.journal.read()
    done = dataset.done_blocks()
    missing = dataset.missing_blocks()
    marker = dataset.created
    complete = not missing and not dataset.missing_darks()
    return {
        "path": str(dataset.path),
        "format": marker.get("format"),
        "software_version": marker.get("software_version"),
        "created": marker.get("created"),
        "layout": layout.to_dict(),
        "complete": complete,
        "completeness": dataset.completeness(),
        "frames": {"done": dataset.frames_done(), "total": dataset.frames_total()},
        "blocks": {
            "done": len(done),
            "total": len(done) + len(missing),
            "missing": [list(block) for block in missing[:MISSING_LISTED]],
            "missing_count": len(missing),
        },
        "darks": {
            "done": sorted(dataset.done_darks()),
            "missing": dataset.missing_darks(),
        },
        "journal": journal_summary(events),
        "missing_chunks": dataset.missing_chunks(),  # written, then lost: the dataset is damaged
        "raw_bytes": layout.raw_nbytes,
        "raw_bytes_on_disk": disk_bytes(dataset.path / "raw"),
        "field": field_state(dataset.path) == "processed",
        "missing_field_chunks": missing_field_chunks(dataset.path),
        "field_state": field_state(dataset.path),
        "preview": (dataset.path / "preview" / "zarr.json").is_file(),
        "matte": _matte_summary(dataset.path),
        "resume": None if complete else f"dualstage scan --resume {dataset.path}",
        "plan": dataset.plan,
        "instrument": dataset.instrument,
        "calibration": calibration_summary(dataset.calibration),
    }


def _matte_summary(path: Path) -> dict[str, Any] | None:
    """The summary ``field_spots.write_spots`` left in ``spots/``'s attributes, or None (not made)."""
    try:
        attributes = json.loads((path / "spots" / "zarr.json").read_text()).get("attributes", {})
    except (OSError, ValueError):
        return None
    summary = attributes.get("summary")
    return summary if isinstance(summary, dict) else None


def field_state(path: Path) -> str:
    """``"processed"``, ``"interrupted"`` (``field/`` is there without the attributes that ``dualstage
    process`` writes last: it was stopped, and the field is unusable until it runs again) or ``"none"``."""
    meta = Path(path) / "field" / "zarr.json"
    if not meta.is_file():
        return "none"
    try:
        attributes = json.loads(meta.read_text()).get("attributes", {})
    except (OSError, ValueError, AttributeError):
        return "interrupted"
    return "processed" if isinstance(attributes, dict) and "units" in attributes else "interrupted"


def missing_field_chunks(path: Path) -> list[str]:
    """The chunk files of a processed field's reflectance that are not on disk (deleted after ``process``:
    they would read as zeros), as ``field/reflectance: FILE``. Only for a field made with the record of
    its blocks (``field/blocks_done``), whose every chunk is written, zeros too; [] for older ones."""
    if field_state(path) != "processed" or not (Path(path) / "field" / "blocks_done" / "zarr.json").is_file():
        return []
    array = zarr.open_array(os.fspath(Path(path) / "field" / "reflectance"), mode="r")
    grid = [range(math.ceil(size / chunk)) for size, chunk in zip(array.shape, array.chunks, strict=True)]
    missing = []
    for coords in itertools.product(*grid):
        file = Path(path) / "field" / "reflectance" / array.metadata.encode_chunk_key(coords)
        if not file.is_file():
            missing.append(f"field/reflectance: {file.relative_to(path)}")
    return missing


def missing_field_error(dataset: Dataset) -> InputError:
    """The error for a dataset without a usable field, saying what to run: ``dualstage process``, or first
    ``dualstage scan --resume`` if the scan is unfinished (``process`` refuses an incomplete scan)."""
    path = dataset.path
    if not dataset.is_complete():
        return InputError(
            f"{path}: has no reflectance field yet, and the scan is unfinished: "
            f"finish it with `dualstage scan --resume {path}`, then run `dualstage process {path}`"
        )
    return InputError(f"{path}: has no reflectance field yet; run `dualstage process {path}`")
