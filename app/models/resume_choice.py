"""Which datasets can be resumed, and what one holds, for the resume dialog (Qt-free; reads the disk).

``scan_folder_datasets`` lists the datasets in a folder with whether each is complete; ``resume_summary``
says, from ``dataset_info`` (what ``dualstage info`` prints), whether a dataset is complete, how many of
its scan frames and dark frames are written, its exposures, and when its journal was last written. A
complete dataset cannot be resumed: the summary says so and why.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

from dualstage.instrument.dataset import Dataset
from dualstage.instrument.dataset_info import dataset_info

from .scan_status import FrameCounts


@dataclass(frozen=True)
class ListedDataset:
    """A dataset in the scan folder: ``path``, ``complete``, ``completeness`` (0 to 1 of all frames)."""

    path: Path
    complete: bool
    completeness: float

    def describe(self) -> str:
        """``"scan-20250101-120000 — incomplete, 50 %"``, or ``"... — complete"``."""
        state = "complete" if self.complete else f"incomplete, {100 * self.completeness:.0f} %"
        return f"{self.path.name} \N{EM DASH} {state}"


@dataclass(frozen=True)
class ResumeSummary:
    """What the dialog says of the chosen dataset; ``can_resume`` only for an incomplete one."""

    path: Path
    complete: bool
    text: str

    @property
    def can_resume(self) -> bool:
        return not self.complete


def scan_folder_datasets(folder: Path) -> list[ListedDataset]:
    """The datasets directly in ``folder``, newest name last (other folders are left out)."""
    listed = []
    for path in sorted(p for p in folder.iterdir() if p.is_dir() and (p / "zarr.json").is_file()):
        try:
            dataset = Dataset.open(path)
            listed.append(ListedDataset(path, dataset.is_complete(), dataset.completeness()))
        except (OSError, ValueError):
            continue  # not a dataset this version reads: not one to resume
    return listed


def resume_summary(path: Path) -> ResumeSummary:
    """Open the dataset at ``path`` (an ``InputError`` names it when it is none) and summarise it."""
    return summary_of(dataset_info(Dataset.open(path)))


def summary_of(info: dict[str, Any]) -> ResumeSummary:
    """The summary of a dataset from its ``dataset_info``."""
    plan, layout = info["plan"], info["layout"]
    exposures = [float(t) for t in layout.get("exposure_times") or plan.get("exposures", ())]
    dark_frames = int(layout.get("dark_frames", plan.get("dark_frames", 0)))
    bracket = layout.get("bracket", plan.get("bracket", "pass"))
    dark_done = len(info["darks"]["done"]) * dark_frames
    counts = FrameCounts(
        scan_done=int(info["frames"]["done"]) - dark_done,
        scan_total=int(info["frames"]["total"]) - dark_frames * len(exposures),
        dark_done=dark_done,
        dark_total=dark_frames * len(exposures),
    )
    times = ", ".join(_exposure_text(t) for t in exposures)
    last = info["journal"]["last"] or {}
    when = _local_time(last.get("time"))
    lines = [
        "complete: nothing to resume" if info["complete"] else "incomplete: can be resumed",
        f"{counts.written_text()} written ({100 * float(info['completeness']):.0f} %)",
        f"{len(exposures)} exposures ({times}), bracket {bracket}",
        f"last written {when}" + (f" ({last['event']})" if last.get("event") else ""),
    ]
    if info["complete"]:
        lines.append(f"next: dualstage process {info['path']}")
    return ResumeSummary(Path(info["path"]), bool(info["complete"]), "\n".join(lines))


def _local_time(stamp: object) -> str:
    """A journal's ISO 8601 UTC time in local time, to the second; ``"never"`` without one."""
    if not isinstance(stamp, str):
        return "never"
    try:
        return datetime.fromisoformat(stamp).astimezone().strftime("%Y-%m-%d %H:%M:%S")
    except ValueError:
        return stamp


def _exposure_text(seconds: float) -> str:
    if seconds >= 1.0:
        return f"{seconds:.3g} s"
    if seconds >= 1e-3:
        return f"{seconds * 1e3:.3g} ms"
    return f"{seconds * 1e6:.3g} \N{MICRO SIGN}s"
