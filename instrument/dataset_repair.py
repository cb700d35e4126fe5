"""``dualstage verify --repair``: a damaged dataset made ready for the commands that make its data again.

Nothing measured is invented here. A damaged raw block (its frames or any of its telemetry) has its chunk
files removed and an ``invalidated`` line journaled, so the journal no longer lists it and ``scan
--resume`` takes it again; a damaged set of dark frames likewise. A damaged block of the field has its
chunks removed and is marked not done in the field's record (``field_resume``), and the field's finished
attributes are taken off, so ``process`` continues with just those blocks (and writes the preview again).
Damage to the field's tables or record removes the field, damage to the preview the preview: ``process``
makes them again. A missing journal is rebuilt from the blocks whose every chunk is on disk and sound (zarr
renames a chunk into place whole, and a block's chunks were durable before its line was journaled), after
a ``journal_rebuilt`` line. The rays are not re-made: their damage is reported and left. Half-written
``*.partial`` files are removed. The dataset's writer lock is held throughout.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zarr

from .dataset import Dataset
from .dataset_lock import WriterLock, remove_partial_chunks
from .dataset_verify import FIELD_BLOCK_ARRAYS, ChunkDamage, Remedy, VerifyReport, verify_dataset
from .journal import JOURNAL_NAME

#: The field's attributes that ``process`` writes last; without ``units`` the field is unfinished.
FINISHED = "units"


@dataclass
class RepairReport:
    """What ``repair_dataset`` did (``actions``), what it could not mend (``left``), and the raw blocks
    (``rescan``, with dark-frame sets) and field blocks (``reprocess``) now to be made again."""

    path: Path
    found: VerifyReport
    actions: list[str] = field(default_factory=list)
    left: list[str] = field(default_factory=list)
    rescan: int = 0
    reprocess: bool = False

    def next_steps(self) -> list[str]:
        steps = []
        if self.rescan:
            steps.append(
                f"dualstage scan --resume {self.path}   (takes the {self.rescan} invalidated set(s) again)"
            )
        if self.rescan or self.reprocess:
            steps.append(f"dualstage process {self.path}")
        return steps

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "found": self.found.to_dict(),
            "actions": self.actions,
            "left": self.left,
            "next": self.next_steps(),
        }


def repair_dataset(path: str | os.PathLike[str]) -> RepairReport:
    """Verify the dataset at ``path`` and mend what can be mended (module docstring)."""
    dataset = Dataset.open(Path(path), writable=True)
    with WriterLock(dataset.path, "verify --repair") as lock:
        found = verify_dataset(dataset.path)
        actions = [*lock.notes, *remove_partial_chunks(dataset.path)]
        report = RepairReport(dataset.path, found, actions=actions)
        if not (dataset.path / JOURNAL_NAME).is_file():
            _rebuild_journal(dataset, found, report)
        raw = [d for d in found.damage if d.remedy is Remedy.RESCAN]
        _invalidate_raw(dataset, raw, report)
        rescanned = {(d.coords[1], d.coords[2]) for d in raw if d.array != "raw/dark"}
        darks = any(d.array == "raw/dark" for d in raw)
        field_damage = [d for d in found.damage if d.remedy is Remedy.REPROCESS]
        _mend_field(dataset, field_damage, rescanned, darks, report)
        report.left += [
            f"{d.line()}: cannot be made again; restore it from a copy"
            for d in found.damage
            if d.remedy is Remedy.RESTORE
        ]
        report.left += [p for p in found.problems if not p.startswith(JOURNAL_NAME + " is missing")]
        return report


def _rebuild_journal(dataset: Dataset, found: VerifyReport, report: RepairReport) -> None:
    damaged = {(dataset.path / d.file).resolve() for d in found.damage}

    def sound(files: list[Path]) -> bool:
        return bool(files) and all(f.is_file() and f.resolve() not in damaged for f in files)

    journal = dataset.journal
    blocks = [b for b in dataset.all_blocks() if sound([f for _, f in dataset.block_files(*b)])]
    darks = [e for e in range(dataset.layout.exposures) if sound(dataset.dark_files(e))]
    journal.append("journal_rebuilt", blocks=len(blocks), darks=len(darks), by="dualstage verify --repair")
    for exposure, bi, bj in blocks:
        journal.append("block", exposure=exposure, block=[bi, bj], rebuilt=True)
    for exposure in darks:
        journal.append("dark", exposure=exposure, rebuilt=True)
    report.actions.append(
        f"{JOURNAL_NAME} was missing: rebuilt from the chunks on disk ({len(blocks)} of "
        f"{len(dataset.all_blocks())} blocks, {len(darks)} dark-frame set(s) whole and sound)"
    )


def _invalidate_raw(dataset: Dataset, damage: list[ChunkDamage], report: RepairReport) -> None:
    blocks = sorted({d.coords[:3] for d in damage if d.array != "raw/dark"})
    darks = sorted({d.coords[0] for d in damage if d.array == "raw/dark"})
    done, done_darks = dataset.done_blocks(), dataset.done_darks()
    for e, bi, bj in blocks:
        for _, file in dataset.block_files(e, bi, bj):
            with contextlib.suppress(FileNotFoundError):
                file.unlink()
        if (e, bi, bj) in done:
            dataset.journal.append("invalidated", exposure=e, block=[bi, bj], reason="damaged chunk")
        report.actions.append(
            f"block ({bi}, {bj}) of exposure {e}: its chunks removed, marked to be scanned again"
        )
    for e in darks:
        for file in dataset.dark_files(e):
            with contextlib.suppress(FileNotFoundError):
                file.unlink()
        if e in done_darks:
            dataset.journal.append("invalidated", exposure=e, dark=True, reason="damaged chunk")
        report.actions.append(f"dark frames of exposure {e}: removed, marked to be taken again")
    report.rescan = len(blocks) + len(darks)


def _mend_field(
    dataset: Dataset,
    damage: list[ChunkDamage],
    rescanned: set[tuple[int, int]],
    darks: bool,
    report: RepairReport,
) -> None:
    """Mend ``field/`` and ``preview/`` for their own ``damage`` and for the raw blocks ``rescanned``
    (block row, column) and dark frames (``darks``) to be taken again. A finished field with no damage of
    its own is left: it was made from the frames before their damage, and ``process`` after the rescan
    makes it again whole. An unfinished one (stopped, or unfinished here) must not keep blocks made from
    frames that will be replaced."""
    root = zarr.open_group(os.fspath(dataset.path), mode="r+")
    report.reprocess = bool(damage)
    if any(d.array.startswith("preview/") for d in damage) and "preview" in root:
        del root["preview"]
        report.actions.append("preview/: damaged, removed (process writes it again)")
    if "field" not in root:
        return
    group: Any = root["field"]
    own = [d for d in damage if d.array.startswith("field/")]
    if not own and (FINISHED in group.attrs or not (rescanned or darks)):
        return
    per_block = all(d.array in FIELD_BLOCK_ARRAYS for d in own)
    if darks or not (per_block and "blocks_done" in group and "partial" in group.attrs):
        del root["field"]
        report.reprocess = True
        report.actions.append("field/: damaged beyond its blocks, removed (process makes it again)")
        return
    blocks = sorted({(d.coords[0], d.coords[1]) for d in own} | rescanned)
    for bi, bj in blocks:
        for name in FIELD_BLOCK_ARRAYS:
            array: Any = group[name.removeprefix("field/")]
            key = array.metadata.encode_chunk_key((bi, bj, *([0] * (array.ndim - 2))))
            with contextlib.suppress(FileNotFoundError):
                (dataset.path / name / key).unlink()
        group["blocks_done"][bi, bj] = False
    if FINISHED in group.attrs:
        del group.attrs[FINISHED]  # unfinished: render refuses it, process continues it
    report.reprocess = True
    report.actions.append(
        f"field/: {len(blocks)} block(s) removed and marked not done "
        f"({', '.join(f'({bi}, {bj})' for bi, bj in blocks)}); process makes them again"
    )
