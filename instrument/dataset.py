"""One scan in one Zarr v3 store plus its journal: docs/dataset.md is the contract this module implements.

``Dataset.create`` lays out every raw, telemetry and ray array; the scan runner fills it block by block with
``write_block`` (and ``write_dark``), each of which makes the block's chunk files durable before it journals
the block, so the journal alone says what is complete (``done_blocks``, ``missing_blocks``). A block written
again on resume replaces its chunks whole (zarr writes a chunk to a temporary file and renames it over the
old one), so a chunk torn by a crash is never merged with. Each write is three steps (``StagedWrite``:
store, make durable, journal), which ``dataset_write_behind.WriteBehind`` runs on two threads so that the
scan's next block compresses while the last one is fsync'ed.
"""

from __future__ import annotations

import asyncio
import errno
import itertools
import json
import math
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from numpy.typing import NDArray
from zarr.core.sync import sync
from zarr.errors import NodeNotFoundError

from dualstage.processing.errors import InputError

from .dataset_arrays import TELEMETRY, WRITE_ALL, check_frames, check_rays, check_telemetry, create_arrays
from .dataset_layout import DEFAULT_BLOCK, Layout, done_from_events
from .durable import DurableTree, fsync_tree
from .journal import JOURNAL_NAME, Journal, utc_now

__all__ = ["DEFAULT_BLOCK", "FORMAT", "TELEMETRY", "Dataset", "DatasetWriteError", "Layout", "StagedWrite"]

#: The dataset format this version reads and writes (the ``dualstage.format`` attribute).
FORMAT = 1

#: Telemetry arrays that datasets written by an earlier dualstage lack (they open, resume and process
#: without them; a block written to such a dataset leaves these values out).
ADDED_TELEMETRY = frozenset({"session"})


def damaged_metadata(file: Path, exc: json.JSONDecodeError) -> InputError:
    """The error for a metadata file (``zarr.json``) that is not valid JSON: the file named, what to do."""
    return InputError(
        f"{file}: damaged metadata, not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno}): "
        "the dataset cannot be read as it is; restore that file from a copy of the dataset"
    )


class DatasetWriteError(OSError):
    """Writing or syncing a dataset's files failed; nothing was journaled for what was being written."""


@dataclass(frozen=True, eq=False)
class StagedWrite:
    """One checked write of a dataset, not yet done (``Dataset.stage_block``, ``stage_dark``): done by
    ``Dataset.store``, ``make_durable`` and ``journal_written``, in that order (``write_staged`` does all
    three in one thread; ``WriteBehind`` pipelines them over two)."""

    what: str  # names it in errors: "block (1, 2) of exposure 0"
    writes: tuple[tuple[zarr.Array[Any], tuple[Any, ...], NDArray[Any]], ...]  # (array, selection, value)
    event: str  # its journal line: event and fields
    fields: Mapping[str, Any]


def software_version() -> str:
    try:
        return version("dualstage")
    except PackageNotFoundError:  # a source tree that was never installed
        return "0+unknown"


def _json_attr(name: str, value: object) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise InputError(f"{name}: expected a mapping, got {type(value).__name__}")
    try:
        return dict(json.loads(json.dumps(value)))
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: not JSON-compatible: {exc}") from None


class Dataset:
    """A dataset directory: a Zarr v3 group (docs/dataset.md) and ``journal.jsonl``.

    Make one with ``Dataset.create`` or ``Dataset.open``; a dataset opened without ``writable`` refuses
    writes.
    """

    def __init__(self, path: Path, group: zarr.Group, *, writable: bool) -> None:
        self._path = path
        self._group = group
        self._writable = writable
        attrs: dict[str, Any] = dict(group.attrs.asdict())
        self._attrs = attrs
        self._layout = Layout.from_dict(attrs.get("layout"), source=f"{path}: layout")
        self._journal = Journal(path / JOURNAL_NAME)
        self._durable = DurableTree(path.absolute())
        self._done_cache: tuple[int, set[tuple[int, int, int]], set[int]] = (-1, set(), set())
        self._frames = self._array("raw/frames")
        self._telemetry = {
            name: self._array(f"telemetry/{name}")
            for name in TELEMETRY
            if name not in ADDED_TELEMETRY or self._has(f"telemetry/{name}")
        }
        self._dark = self._array("raw/dark") if self._layout.dark_frames else None

    def _has(self, name: str) -> bool:
        try:
            return name in self._group
        except json.JSONDecodeError:
            return True  # there, but damaged: ``_array`` names the file

    def _array(self, name: str) -> zarr.Array[Any]:
        try:
            node = self._group.get(name)
        except json.JSONDecodeError as exc:
            raise damaged_metadata(self._path / name / "zarr.json", exc) from None
        if not isinstance(node, zarr.Array):
            raise InputError(f"{self._path}: not a complete dualstage dataset: array {name} is missing")
        return node.with_config(WRITE_ALL)  # the runtime config is not stored: say it again

    # --- making and opening ------------------------------------------------------------------------
    @classmethod
    def create(
        cls,
        path: str | Path,
        layout: Layout,
        *,
        plan: Mapping[str, Any],
        instrument: Mapping[str, Any],
        calibration: Mapping[str, Any],
        rays: tuple[NDArray[np.floating[Any]], NDArray[np.floating[Any]]],
    ) -> Dataset:
        """Make a new dataset at ``path`` (absent or an empty directory) with every array laid out.

        ``rays`` are the world origin and unit direction of every scan pixel, each shape (rows, cols, 3).
        The ``dualstage`` attribute is written last: a directory without it was never finished.
        """
        path = Path(path)
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise FileExistsError(errno.EEXIST, "already exists and is not an empty directory", str(path))
        origin, direction = check_rays(rays, layout)
        attrs = {
            "plan": _json_attr("plan", plan),
            "instrument": _json_attr("instrument", instrument),
            "calibration": _json_attr("calibration", calibration),
            "layout": layout.to_dict(),
        }
        existing = next(p for p in path.absolute().parents if p.exists())  # what zarr's mkdir builds on
        # Built beside its final name and renamed when whole: an interrupted create leaves no half dataset
        # at `path` (only a `.partial-*` folder, removed on the way out when it can be).
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            staging = Path(tempfile.mkdtemp(prefix=f".{path.name}.partial-", dir=path.parent))
        except OSError as exc:  # named by the path asked for, not the staging folder's internal name
            raise type(exc)(
                exc.errno, f"cannot make the dataset there ({exc.strerror}): choose another folder", str(path)
            ) from None
        try:
            group = zarr.open_group(staging, mode="a")
            create_arrays(group, layout, origin, direction)
            (staging / JOURNAL_NAME).touch()
            group.update_attributes(
                {
                    "dualstage": {
                        "format": FORMAT,
                        "software_version": software_version(),
                        "created": utc_now(),
                    },
                    **attrs,
                }
            )
            fsync_tree(staging, up_to=existing)
            if path.exists():
                path.rmdir()  # empty, checked above
            staging.rename(path)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        fsync_tree(path, up_to=existing)
        return cls(path, zarr.open_group(path, mode="r+"), writable=True)

    @classmethod
    def open(cls, path: str | Path, *, writable: bool = False) -> Dataset:
        """Open an existing dataset; ``InputError`` naming ``path`` when it is not one this version reads."""
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(errno.ENOENT, "no such dataset", str(path))
        if not path.is_dir():
            raise InputError(f"{path}: not a dualstage dataset (a dataset is a directory)")
        try:
            group = zarr.open_group(path, mode="r+" if writable else "r")
        except (NodeNotFoundError, zarr.errors.ContainsArrayError, zarr.errors.MetadataValidationError):
            raise InputError(f"{path}: not a dualstage dataset (no Zarr v3 group there)") from None
        except json.JSONDecodeError as exc:
            raise damaged_metadata(path / "zarr.json", exc) from None
        marker = group.attrs.get("dualstage")
        if not isinstance(marker, dict):
            raise InputError(f"{path}: not a dualstage dataset (the group has no 'dualstage' attribute)")
        if marker.get("format") != FORMAT:
            raise InputError(
                f"{path}: dataset format {marker.get('format')!r} is not one this dualstage reads "
                f"(format {FORMAT}); a newer dualstage may read it"
            )
        return cls(path, group, writable=writable)

    # --- what it holds ----------------------------------------------------------------------------
    @property
    def path(self) -> Path:
        return self._path

    @property
    def layout(self) -> Layout:
        return self._layout

    @property
    def plan(self) -> dict[str, Any]:
        return dict(self._attrs.get("plan") or {})

    @property
    def instrument(self) -> dict[str, Any]:
        return dict(self._attrs.get("instrument") or {})

    @property
    def calibration(self) -> dict[str, Any]:
        return dict(self._attrs.get("calibration") or {})

    @property
    def created(self) -> dict[str, Any]:
        """The ``dualstage`` attribute: format, software version, creation time."""
        return dict(self._attrs["dualstage"])

    @property
    def journal(self) -> Journal:
        return self._journal

    @property
    def frames(self) -> zarr.Array[Any]:
        """``raw/frames``, shape (E, R, C, H, W, 3)."""
        return self._frames

    @property
    def dark(self) -> zarr.Array[Any] | None:
        """``raw/dark``, shape (E, D, H, W, 3), or None when the plan takes no dark frames."""
        return self._dark

    def telemetry(self, name: str) -> zarr.Array[Any]:
        """``telemetry/NAME``, shape (E, R, C, ...); names in ``telemetry_names``."""
        if name not in self._telemetry:
            raise ValueError(f"telemetry: no array {name!r}; there are {', '.join(self._telemetry)}")
        return self._telemetry[name]

    @property
    def telemetry_names(self) -> tuple[str, ...]:
        """The telemetry arrays it has: ``TELEMETRY``'s, less ``ADDED_TELEMETRY`` in an older dataset."""
        return tuple(self._telemetry)

    def rays(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World origin and unit direction of every scan pixel, each shape (R, C, 3)."""
        origin = np.asarray(self._array("rays/origin")[...], dtype=np.float64)
        return origin, np.asarray(self._array("rays/direction")[...], dtype=np.float64)

    def read_block(self, exposure: int, bi: int, bj: int) -> NDArray[Any]:
        """Raw frames of one block, shape (rb, cb, H, W, 3)."""
        rows, cols = self._layout.block_slices(bi, bj)
        return np.asarray(self._frames[exposure, rows, cols])

    def missing_chunks(self) -> list[str]:
        """The chunk files that the journal says were written and that are not on disk (a file deleted
        after the scan: zarr would read its values as zeros, silently), as ``array path: file``; the
        frames' and every telemetry array's, of every block the journal lists."""
        missing = []
        for exposure, bi, bj in sorted(self.done_blocks()):
            for array, file in self.block_files(exposure, bi, bj):
                if not file.is_file():
                    missing.append(f"{array}: {file.relative_to(self._durable.root)}")
        return missing

    def block_files(self, exposure: int, bi: int, bj: int) -> list[tuple[str, Path]]:
        """``(array path, chunk file)`` of every chunk block ``(bi, bj)`` of ``exposure`` is stored in:
        its frames' and each telemetry array's."""
        rows, cols = self._layout.block_slices(bi, bj)
        return [
            (array.path, file)
            for array in (self._frames, *self._telemetry.values())
            for file in self._chunk_files(array, (exposure, rows, cols))
        ]

    def dark_files(self, exposure: int) -> list[Path]:
        """The chunk files of the dark frames of ``exposure`` (none when the plan takes no dark frames)."""
        return [] if self._dark is None else self._chunk_files(self._dark, (exposure,))

    # --- writing ----------------------------------------------------------------------------------
    def write_block(
        self, exposure: int, bi: int, bj: int, frames: NDArray[Any], telemetry: Mapping[str, NDArray[Any]]
    ) -> None:
        """Store one block of one exposure, make it durable, then journal it.

        ``frames`` shape (rb, cb, H, W, 3) of the layout's dtype, ``telemetry`` every key of ``TELEMETRY``
        with shape (rb, cb, ...); (rb, cb) is the block's own size (edge blocks are smaller). Raises
        ``ValueError`` naming a bad argument before anything is written, ``DatasetWriteError`` when a
        write or fsync fails (nothing journaled; the block stays missing). ``WriteBehind`` does the same
        in the background, the next block compressed while this one is fsync'ed.
        """
        self.write_staged(self.stage_block(exposure, bi, bj, frames, telemetry))

    def write_dark(self, exposure: int, frames: NDArray[Any]) -> None:
        """Store the dark frames of one exposure, shape (D, H, W, 3), durably, then journal ``dark``."""
        self.write_staged(self.stage_dark(exposure, frames))

    def stage_block(
        self, exposure: int, bi: int, bj: int, frames: NDArray[Any], telemetry: Mapping[str, NDArray[Any]]
    ) -> StagedWrite:
        """``write_block``'s checks (``ValueError``), nothing written: the write, for ``write_staged``.
        The staged write holds ``frames`` and ``telemetry`` themselves, not copies."""
        self._check_writable()
        layout = self._layout
        self._check_exposure(exposure)
        rows, cols = layout.block_slices(bi, bj)
        shape = (rows.stop - rows.start, cols.stop - cols.start)
        values = {"frames": check_frames("frames", frames, (*shape, *layout.frame_shape), layout.dtype)}
        unknown = sorted(set(telemetry) - set(TELEMETRY))
        missing = [name for name in TELEMETRY if name not in telemetry]
        if unknown or missing:
            raise ValueError(
                "telemetry: " + (f"unknown key {unknown[0]!r}" if unknown else f"missing key {missing[0]!r}")
            )
        for name, (dtype, tail, _) in TELEMETRY.items():
            if name in self._telemetry:  # an older dataset has no array for what was added since
                values[name] = check_telemetry(name, telemetry[name], (*shape, *tail), dtype)
        arrays = {"frames": self._frames, **self._telemetry}
        # The exposure as a slice of one and each value with that axis (a view): the value then has the
        # chunk's own shape, which Zarr stores as it is; with an integer index Zarr first fills a new
        # chunk-sized array and copies the block into it (two passes over 57 MB of 12-bit frames).
        selection = (slice(exposure, exposure + 1), rows, cols)
        return StagedWrite(
            f"block ({bi}, {bj}) of exposure {exposure}",
            tuple((arrays[name], selection, value[np.newaxis]) for name, value in values.items()),
            "block",
            {"exposure": exposure, "block": [bi, bj]},
        )

    def stage_dark(self, exposure: int, frames: NDArray[Any]) -> StagedWrite:
        """``write_dark``'s checks (``ValueError``), nothing written: the write, for ``write_staged``."""
        self._check_writable()
        self._check_exposure(exposure)
        if self._dark is None:
            raise ValueError(f"{self._path}: this dataset takes no dark frames (dark_frames = 0)")
        layout = self._layout
        value = check_frames("frames", frames, (layout.dark_frames, *layout.frame_shape), layout.dtype)
        what = f"dark frames of exposure {exposure}"
        return StagedWrite(what, ((self._dark, (exposure,), value),), "dark", {"exposure": exposure})

    def write_staged(self, staged: StagedWrite) -> None:
        """Do ``staged`` whole: ``store``, ``make_durable``, ``journal_written``, in this thread."""
        self.store(staged)
        self.make_durable(staged)
        self.journal_written(staged)

    def store(self, staged: StagedWrite) -> None:
        """Write (compress) every array's chunks of ``staged`` at once (the frames compress while the
        telemetry is written): in the page cache, not yet durable. ``DatasetWriteError`` if one fails."""
        writes = staged.writes
        results = sync(_store_all(writes))
        for (array, _, _), result in zip(writes, results, strict=True):
            if isinstance(result, OSError):
                raise DatasetWriteError(
                    f"{self._path}: {staged.what}: writing {array.path} failed: {result}"
                ) from result
            if isinstance(result, BaseException):
                raise result

    def make_durable(self, staged: StagedWrite) -> None:
        """Check that each chunk file ``store`` wrote is there, fsync them and their directories;
        ``DatasetWriteError`` if not."""
        files = [
            file for array, selection, _ in staged.writes for file in self._chunk_files(array, selection)
        ]
        try:
            for file in files:
                if not file.is_file():
                    raise FileNotFoundError(errno.ENOENT, "chunk file missing after the write", str(file))
            self._durable.sync(files)
        except OSError as exc:
            raise DatasetWriteError(f"{self._path}: {staged.what}: making it durable failed: {exc}") from exc

    def journal_written(self, staged: StagedWrite) -> None:
        """Journal ``staged`` as written (after ``make_durable``: the journal lists only durable work)."""
        try:
            self._journal.append(staged.event, **staged.fields)
        except OSError as exc:
            raise DatasetWriteError(
                f"{self._path}: {staged.what}: written, but journaling it failed: {exc}"
            ) from exc

    def _chunk_files(self, array: zarr.Array[Any], selection: tuple[Any, ...]) -> list[Path]:
        """The files of the chunks that ``array[selection] = value`` wrote, by zarr's own key encoding."""
        starts: list[int] = []
        stops: list[int] = []
        for index in (*selection, *(slice(0, n) for n in array.shape[len(selection) :])):
            start = index.start if isinstance(index, slice) else int(index)
            stop = index.stop if isinstance(index, slice) else start + 1
            starts.append(start)
            stops.append(stop)
        ranges = [
            range(a // c, (b - 1) // c + 1) for a, b, c in zip(starts, stops, array.chunks, strict=True)
        ]
        root = self._durable.root / array.path
        return [root / array.metadata.encode_chunk_key(coords) for coords in itertools.product(*ranges)]

    def _check_writable(self) -> None:
        if not self._writable:
            raise ValueError(f"{self._path}: opened read-only (Dataset.open(..., writable=True) to write)")

    def _check_exposure(self, exposure: int) -> None:
        if not 0 <= exposure < self._layout.exposures:
            raise ValueError(f"exposure: {exposure} is not one of the {self._layout.exposures} exposures")

    # --- progress, from the journal alone ---------------------------------------------------------
    def done_blocks(self) -> set[tuple[int, int, int]]:
        """``(exposure, bi, bj)`` of every block the journal lists as written."""
        return set(self._done()[0])

    def done_darks(self) -> set[int]:
        """Exposures whose dark frames the journal lists as written."""
        return set(self._done()[1])

    def all_blocks(self) -> list[tuple[int, int, int]]:
        """Every ``(exposure, bi, bj)`` in acquisition order: exposure by exposure for ``bracket = "pass"``,
        every exposure of a block before the next block for ``"point"``; blocks row by row."""
        nbr, nbc = self._layout.blocks
        grid = [(bi, bj) for bi in range(nbr) for bj in range(nbc)]
        if self._layout.bracket == "point":
            return [(e, bi, bj) for bi, bj in grid for e in range(self._layout.exposures)]
        return [(e, bi, bj) for e in range(self._layout.exposures) for bi, bj in grid]

    def missing_blocks(self) -> list[tuple[int, int, int]]:
        """The blocks not yet written, in ``all_blocks`` order: what ``--resume`` acquires."""
        done = self._done()[0]
        return [block for block in self.all_blocks() if block not in done]

    def missing_darks(self) -> list[int]:
        """Exposures whose dark frames are still to take (none when the plan takes no dark frames)."""
        if not self._layout.dark_frames:
            return []
        done = self._done()[1]
        return [e for e in range(self._layout.exposures) if e not in done]

    def frames_done(self) -> int:
        """Raw frames written, dark frames included."""
        blocks, darks = self._done()
        layout = self._layout
        return (
            sum(math.prod(layout.block_shape(bi, bj)) for _, bi, bj in blocks)
            + len(darks) * layout.dark_frames
        )

    def frames_total(self) -> int:
        """Raw frames of a complete scan, dark frames included."""
        return self._layout.frame_count + self._layout.exposures * self._layout.dark_frames

    def completeness(self) -> float:
        """Fraction of all frames (dark frames included) written, 0 to 1."""
        return self.frames_done() / self.frames_total()

    def is_complete(self) -> bool:
        return not self.missing_blocks() and not self.missing_darks()

    def _done(self) -> tuple[set[tuple[int, int, int]], set[int]]:
        events = self._journal.read()
        if self._done_cache[0] == len(events):
            return self._done_cache[1], self._done_cache[2]
        blocks, darks = done_from_events(events, self._layout, source=str(self._journal.path))
        self._done_cache = (len(events), blocks, darks)
        return blocks, darks


async def _store_all(
    writes: Sequence[tuple[zarr.Array[Any], tuple[Any, ...], NDArray[Any]]],
) -> list[BaseException | None]:
    """Run every ``array[selection] = value`` concurrently; wait for all, returning each one's exception."""
    return await asyncio.gather(
        *(array.async_array.setitem(selection, value) for array, selection, value in writes),
        return_exceptions=True,
    )
