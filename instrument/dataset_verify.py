"""Every chunk of a dataset checked: there where it must be, and matching its checksum (``dualstage verify``).

A chunk is *required* when something says it was written: the journal, for a block of ``raw/frames`` and of
every ``telemetry/`` array and for a set of dark frames; the field's finished attributes, for every chunk of
``field/reflectance`` (and of ``field/clipped`` in a field made with checksums: ``process`` writes them
all, zeros too); ``rays/`` always. Any other chunk is checked where it is on disk (one that is not there
reads as the fill value, as zarr means it to).

A chunk of an array that ends with the ``crc32c`` codec (``dataset_arrays.CHECKSUM``: every array written
since checksums came in) is checked without decompressing: its last four bytes against the CRC-32C of the
rest, and a blosc stream's length against its header. The ``quick`` check reads only that header and the
file's size: it finds deleted, emptied and truncated chunks at the cost of a few bytes a chunk (``process``
and ``render`` run it before they start); a flipped byte needs the full check, which zarr also makes on
every read. A chunk of an older array without the codec is decoded through zarr, after the blosc header's
length is checked (a truncated blosc stream can crash the decompressor rather than fail).
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

import google_crc32c
import zarr
from zarr.codecs import BloscCodec, Crc32cCodec
from zarr.core.metadata import ArrayV3Metadata

from dualstage.processing.errors import InputError

from .dataset import Dataset
from .dataset_info import field_state
from .dataset_layout import Layout
from .journal import JOURNAL_NAME

#: The arrays ``process`` reads: raw frames and dark frames, telemetry, rays.
RAW_ARRAYS = ("raw/", "telemetry/", "rays/")
#: The arrays whose chunks are blocks of scan pixels of one exposure: (exposure, block row, block column).
RAW_BLOCK_ARRAYS = ("raw/frames", "telemetry/")
#: The field's arrays chunked by block of scan pixels: (block row, block column).
FIELD_BLOCK_ARRAYS = ("field/reflectance", "field/clipped", "field/block_summary")
BLOSC_HEADER = 16

Progress = Callable[[int, int], None]


class Remedy(StrEnum):
    """What mends a damaged chunk."""

    RESCAN = "rescan"  # raw data: `verify --repair` marks its block missing, `scan --resume` takes it again
    REPROCESS = "reprocess"  # the field or the preview: `verify --repair`, then `process` makes it again
    RESTORE = "restore"  # measured once and not re-made (the rays): restore from a copy of the dataset


@dataclass(frozen=True)
class ChunkDamage:
    """One damaged chunk: ``array`` (``raw/frames``), its chunk ``coords``, its ``file`` (relative to the
    dataset), what is wrong (``problem``), what it holds (``affects``) and what mends it."""

    array: str
    coords: tuple[int, ...]
    file: str
    problem: str
    affects: str
    remedy: Remedy

    def line(self) -> str:
        return f"{self.file}: {self.problem}: {self.affects}"


@dataclass
class VerifyReport:
    """What ``verify_dataset`` found. ``problems`` are the dataset's own (a missing journal); ``partial``
    the half-written chunk files a killed writer left (harmless: nothing reads them)."""

    path: Path
    damage: list[ChunkDamage] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    partial: list[str] = field(default_factory=list)
    chunks: int = 0
    bytes: int = 0
    seconds: float = 0.0
    quick: bool = False
    without_checksums: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.damage and not self.problems

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["path"] = str(self.path)
        data["ok"] = self.ok
        data["damage"] = [
            {**asdict(d), "remedy": str(d.remedy), "coords": list(d.coords)} for d in self.damage
        ]
        return data

    def summary(self, listed: int = 3) -> str:
        """One line: what is damaged (the first ``listed`` named) and what to do."""
        parts = list(self.problems)
        if self.damage:
            names = "; ".join(d.line() for d in self.damage[:listed])
            more = f"; and {len(self.damage) - listed} more" if len(self.damage) > listed else ""
            parts.append(f"{len(self.damage)} damaged chunk(s) ({names}{more})")
        return f"{self.path}: damaged: " + "; ".join(parts) + f"; {next_steps(self)}"


def next_steps(report: VerifyReport) -> str:
    """What the operator does about ``report``'s damage, as one clause."""
    remedies = {d.remedy for d in report.damage}
    path = report.path
    then = []
    if Remedy.RESCAN in remedies:
        then.append(f"`dualstage scan --resume {path}` takes the damaged blocks again")
    if Remedy.REPROCESS in remedies or Remedy.RESCAN in remedies:
        then.append(f"`dualstage process {path}` makes the field again")
    repair = f"run `dualstage verify --repair {path}`" + (f", then {' and '.join(then)}" if then else "")
    if Remedy.RESTORE in remedies or report.problems:
        return f"restore the damaged files from a copy of the dataset, or {repair}"
    return repair


def verify_dataset(
    path: str | os.PathLike[str],
    *,
    only: tuple[str, ...] | None = None,
    quick: bool = False,
    progress: Progress | None = None,
) -> VerifyReport:
    """Check the chunks of the dataset at ``path`` (those of the arrays whose path starts with one of
    ``only``, or all); ``quick`` checks sizes and headers, not checksums (module docstring)."""
    started = time.perf_counter()
    dataset = Dataset.open(Path(path))
    report = VerifyReport(dataset.path, quick=quick)
    if only is None:
        report.problems += journal_problems(dataset)
        report.partial = sorted(str(p.relative_to(dataset.path)) for p in dataset.path.rglob("*.partial"))
    chunks = list(_chunks(dataset, report, only))
    for done, chunk in enumerate(chunks, start=1):
        problem = chunk.check(quick)
        report.chunks += chunk.exists
        report.bytes += chunk.size
        if problem is not None:
            report.damage.append(chunk.damage(problem))
        if progress is not None:
            progress(done, len(chunks))
    report.seconds = round(time.perf_counter() - started, 3)
    return report


def journal_problems(dataset: Dataset) -> list[str]:
    """The journal's own damage: missing (the dataset's progress would read as nothing done), or a corrupt
    line in the middle."""
    file = dataset.path / JOURNAL_NAME
    if not file.is_file():
        return [f"{JOURNAL_NAME} is missing (what the scan wrote cannot be told without it)"]
    try:
        dataset.journal.read()
    except InputError as exc:
        return [str(exc).removeprefix(f"{file}: ")]
    return []


def refuse_damaged(path: Path, only: tuple[str, ...], *, quick: bool) -> None:
    """``InputError`` with ``VerifyReport.summary`` when the arrays ``only`` of the dataset are damaged."""
    report = verify_dataset(path, only=only, quick=quick)
    if not report.ok:
        raise InputError(report.summary())


@contextlib.contextmanager
def reading(path: Path, only: tuple[str, ...]) -> Iterator[None]:
    """Around code that reads the arrays ``only`` of the dataset at ``path``: an error it raises (a
    checksum that did not match, a chunk that did not decode) becomes the ``InputError`` naming the
    damaged chunks a full check then finds; an error with the arrays sound is raised as it was."""
    try:
        yield
    except InputError:
        raise
    except Exception:
        report = verify_dataset(path, only=only)
        if report.ok:
            raise
        raise InputError(report.summary()) from None


# --- the chunks and their checks -----------------------------------------------------------------------
@dataclass
class _Chunk:
    root: Path
    array: zarr.Array[Any]
    name: str
    coords: tuple[int, ...]
    required: bool
    affects: str
    remedy: Remedy
    exists: bool = False
    size: int = 0

    @property
    def file(self) -> Path:
        return self.root / self.name / self.array.metadata.encode_chunk_key(self.coords)

    def damage(self, problem: str) -> ChunkDamage:
        relative = str(self.file.relative_to(self.root))
        return ChunkDamage(self.name, self.coords, relative, problem, self.affects, self.remedy)

    def check(self, quick: bool) -> str | None:
        """What is wrong with the chunk, or None."""
        file = self.file
        try:
            self.size = file.stat().st_size
        except FileNotFoundError:
            return "missing (deleted after it was written)" if self.required else None
        except OSError as exc:
            return f"unreadable ({exc.strerror})"
        self.exists = True
        checksummed = _checksummed(self.array)
        blosc = any(isinstance(c, BloscCodec) for c in _codecs(self.array))
        tail = 4 if checksummed else 0
        if self.size == 0:
            return "empty (0 bytes)"
        try:
            with file.open("rb") as stream:
                data = stream.read(BLOSC_HEADER) if quick or not checksummed else stream.read()
        except OSError as exc:
            return f"unreadable ({exc.strerror})"
        if self.size < tail + (BLOSC_HEADER if blosc else 1):
            return f"truncated ({self.size} bytes)"
        if blosc:
            claimed = int.from_bytes(data[12:16], "little")
            if claimed + tail != self.size:
                return f"truncated or overwritten ({self.size} bytes, its header says {claimed + tail})"
        elif not checksummed or quick:
            expected = math.prod(self.array.chunks) * self.array.dtype.itemsize + tail  # uncompressed
            if self.size != expected:
                return f"truncated or overwritten ({self.size} bytes, expected {expected})"
        if quick:
            return None
        if checksummed:
            view = memoryview(data)
            if google_crc32c.value(view[:-4]) != int.from_bytes(view[-4:], "little"):
                return "checksum mismatch (its bytes changed after it was written)"
            return None
        try:  # an array written before checksums: decoding is the only check there is
            self.array.get_block_selection(self.coords)
        except Exception as exc:
            return f"does not decode ({type(exc).__name__}: {exc})"
        return None


def _arrays(dataset: Dataset, report: VerifyReport) -> Iterator[tuple[str, zarr.Array[Any]]]:
    """Every array under the dataset, by its ``zarr.json`` (found by walking the folders, not through
    zarr's listing, which warns about the journal and the lock beside the arrays: a warning filter set
    around it would race other threads); a metadata file that is not valid JSON is a problem reported."""
    found = []
    for folder, subfolders, files in os.walk(dataset.path):
        subfolders.sort()
        if "zarr.json" not in files:
            continue
        meta = Path(folder) / "zarr.json"
        name = meta.parent.relative_to(dataset.path).as_posix()
        try:
            node = json.loads(meta.read_text())
        except (OSError, ValueError) as exc:
            report.problems.append(f"{name}/zarr.json: damaged metadata ({exc}): restore it from a copy")
            subfolders.clear()
            continue
        if isinstance(node, dict) and node.get("node_type") == "array":
            subfolders.clear()  # its chunks: no arrays below
            found.append(name)
    for name in sorted(found):
        yield name, zarr.open_array(os.fspath(dataset.path / name), mode="r")


def _chunks(dataset: Dataset, report: VerifyReport, only: tuple[str, ...] | None) -> Iterator[_Chunk]:
    layout = dataset.layout
    try:
        done = dataset.done_blocks()
        darks = dataset.done_darks()
    except InputError:  # a corrupt journal (reported): nothing counts as written
        done, darks = set(), set()
    processed = field_state(dataset.path) == "processed"
    # a field made with the record of its blocks has every chunk written, zeros too
    record = (dataset.path / "field" / "blocks_done" / "zarr.json").is_file()
    preview = _finished_preview(dataset.path)
    spots = _finished_group(dataset.path, "spots", "summary")
    for name, array in _arrays(dataset, report):
        if only is not None and not name.startswith(only):
            continue
        if not _checksummed(array):
            report.without_checksums.append(name)
        grid = [range(math.ceil(s / c)) for s, c in zip(array.shape, array.chunks, strict=True)]
        for coords in itertools.product(*grid):
            required, affects, remedy = _role(
                name, coords, array, layout, done, darks, processed and record, preview, spots
            )
            yield _Chunk(dataset.path, array, name, coords, required, affects, remedy)


def _finished_preview(path: Path) -> bool:
    """Whether ``preview/`` has the attributes written last (a stopped writing has not)."""
    return _finished_group(path, "preview", "version")


def _finished_group(path: Path, group: str, key: str) -> bool:
    """Whether the group's attributes hold ``key``, written last (a stopped writing has not)."""
    try:
        attributes = json.loads((path / group / "zarr.json").read_text()).get("attributes", {})
    except (OSError, ValueError, AttributeError):
        return False
    return isinstance(attributes, dict) and key in attributes


def _codecs(array: zarr.Array[Any]) -> tuple[Any, ...]:
    metadata = array.metadata
    return tuple(metadata.codecs) if isinstance(metadata, ArrayV3Metadata) else ()


def _checksummed(array: zarr.Array[Any]) -> bool:
    codecs = _codecs(array)
    return bool(codecs) and isinstance(codecs[-1], Crc32cCodec)


def _rows_cols(layout: Layout, bi: int, bj: int) -> str:
    """``rows 0-1, columns 2-3`` (``row 4``, ``column 2`` for one) of block ``(bi, bj)``."""

    def span(word: str, part: slice) -> str:
        last = part.stop - 1
        return f"{word} {part.start}" if last == part.start else f"{word}s {part.start}-{last}"

    rows, cols = layout.block_slices(bi, bj)
    return f"{span('row', rows)}, {span('column', cols)}"


def _role(  # noqa: PLR0917 - one chunk's facts, all needed
    name: str,
    coords: tuple[int, ...],
    array: zarr.Array[Any],
    layout: Layout,
    done: set[tuple[int, int, int]],
    darks: set[int],
    processed: bool,
    preview: bool,
    spots: bool = False,
) -> tuple[bool, str, Remedy]:
    """Whether the chunk must be there, what it holds, and what mends it. ``processed``: a finished field
    made with the record of its blocks (``field_resume``), whose every reflectance chunk is written;
    ``preview``: a finished preview cache; ``spots``: a finished ``spots/`` (the matte), every chunk
    written."""
    if name == "raw/frames" or name.startswith("telemetry/"):
        e, bi, bj = coords[:3]
        what = "frames" if name == "raw/frames" else f"{name.split('/')[1]} telemetry"
        affects = f"{what} of scan pixels {_rows_cols(layout, bi, bj)} of exposure {e} (block {bi}, {bj})"
        return (e, bi, bj) in done, affects, Remedy.RESCAN
    if name == "raw/dark":
        e, d = coords[:2]
        return e in darks, f"dark frame {d} of exposure {e}", Remedy.RESCAN
    if name.startswith("rays/"):
        return True, f"the {name.split('/')[1]} of every scan pixel's ray", Remedy.RESTORE
    if name.startswith("field/"):
        if name in FIELD_BLOCK_ARRAYS:
            bi, bj = coords[:2]
            affects = f"{name.split('/')[1]} of field {_rows_cols(layout, bi, bj)}"
        else:
            affects = f"the field's {name.split('/')[1].replace('_', ' ')}"
        # every chunk of a field made with checksums is written, zeros too; of older ones the reflectance's
        every = name == "field/reflectance" or _checksummed(array)
        return processed and every, affects, Remedy.REPROCESS
    if name.startswith("preview/"):
        return preview and _checksummed(array), f"the preview cache's {name.split('/')[1]}", Remedy.REPROCESS
    if name.startswith("spots/"):
        return spots and _checksummed(array), f"the matte's and spots' {name.split('/')[1]}", Remedy.REPROCESS
    return False, f"array {name}", Remedy.RESTORE


def report_json(report: VerifyReport) -> str:
    return json.dumps(report.to_dict(), indent=2)
