"""``process``: a dataset's raw frames -> its reflectance field (``field/`` of docs/dataset.md), over Dask.

The graph (:mod:`.field_graph`) reads ``raw/frames`` with ``dask.array.from_zarr`` so that one task holds
every exposure of one block of scan pixels, ``(E, br, bc, H, W, 3)``, and runs the per-pixel chain of
:mod:`.field_kernel` on it. Each task writes its block of ``field/reflectance`` and ``field/clipped``
(chunks are blocks, so no two tasks share a chunk) and returns a small per-pixel summary. The threaded
scheduler runs it by default; a ``dask.distributed`` address runs it on that cluster, whose workers must see
the dataset at the same path. docs/processing.md describes the chain, the output and the measurements.

Reflectance functions are stored as float16 (1/sr; 11 significant bits, about 3 decimal digits, which is
below the sensor noise). If any value would overflow float16 (65504: a very small, very bright spot), the
field is processed again as float32 and the attributes say why.

After the field is written, every function in :data:`PREVIEW_WRITERS` is called with the dataset: the
matte and compact spots (``field_spots.write_spots``, docs/radiometry.md) and the preview cache
(``preview_cache.write_preview``, docs/preview.md).

A ``process`` stopped part way (``cancelled()``, a kill, an error) keeps the blocks it finished, and the
next ``process`` of the same dataset with the same calibration continues with the others
(``field_resume``); ``fresh=True`` starts over. The field counts as processed only once its attributes
are written, last.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import zarr

from dualstage.processing.errors import InputError

from .dataset import Dataset
from .dataset_arrays import checksummed
from .dataset_info import field_state
from .dataset_lock import WriterLock
from .dataset_verify import RAW_ARRAYS, journal_problems, reading, refuse_damaged
from .field_graph import ProcessingStopped, Progress, Scheduler, Summary, block_graph
from .field_kernel import SUMMARY, FieldKernel, FieldRecipe, FieldTarget, kernel_for
from .field_resume import create_record, fingerprint, record_of, resumable
from .field_spots import write_spots
from .preview_cache import write_preview
from .stage_clock import STAGES

#: Called in order with the (reopened) dataset after its field is written: the extension point for
#: representations derived from the field, such as the preview cache (``preview_cache.write_preview``).
#: A writer reads ``field/`` and writes its own group; an exception stops ``process`` with its message.
PREVIEW_WRITERS: list[Callable[[Dataset], None]] = [write_spots, write_preview]

#: Largest finite float16.
FLOAT16_MAX = float(np.finfo(np.float16).max)


class ProcessingCancelled(Exception):
    """``process_dataset`` stopped at ``cancelled()``: ``done`` of ``total`` blocks are stored, and the
    next ``process_dataset`` of the dataset continues from them."""

    def __init__(self, path: Path, done: int, total: int) -> None:
        super().__init__(
            f"{path}: processing cancelled after {done} of {total} blocks; run it again to continue"
        )
        self.done, self.total = done, total


def process_dataset(
    path: str | os.PathLike[str],
    *,
    scheduler: str | None = None,
    progress: Progress | None = None,
    cancelled: Callable[[], bool] | None = None,
    fresh: bool = False,
    reference: bool = False,
) -> dict[str, Any]:
    """Process the dataset at ``path`` into its reflectance field; returns a summary (plain types).

    Parameters
    ----------
    path : path-like
        A complete dataset (docs/dataset.md): 16-bit (linear) raw frames, or 8-bit codes with a calibration
        that holds the camera's response (``camera.response``).
    scheduler : str, optional
        None (or ``"threads"``): Dask's threaded scheduler; ``"sync"``: one thread. A ``dask.distributed``
        scheduler address (``"tcp://host:8786"``): run on that cluster.
    progress : callable, optional
        ``progress(done, total)`` in blocks, called as blocks finish (first with the blocks an earlier,
        stopped run finished).
    cancelled : callable, optional
        Asked after each block; once it returns True, ``ProcessingCancelled`` is raised (the blocks done
        are kept for the next run).
    fresh : bool
        Start over even where a stopped run left blocks to continue from.
    reference : bool
        Run the numpy reference chain instead of the fused one (``field_fast``): for comparisons.

    Returns
    -------
    dict
        Blocks, blocks continued from a stopped run (``resumed_blocks``), scan pixels, texels, raw
        bytes, seconds, raw MB/s (of the blocks this run processed), the reflectance dtype, the largest
        value, clipped texels, and L_avg statistics; ``stage_seconds``, the task seconds of each stage
        (``stage_clock.STAGES``) summed over the threads or workers; ``preview_seconds``, the wall time of
        the ``PREVIEW_WRITERS`` after the field (not in ``seconds`` nor ``raw_mb_per_s``).

    Raises
    ------
    InputError
        An incomplete dataset, an 8-bit one whose calibration has no response, a bad calibration or plan,
        an unreachable scheduler.
    """
    dataset = Dataset.open(Path(path))
    _check_processable(dataset)
    layout = dataset.layout
    recipe = dataclasses.replace(
        FieldRecipe.from_dataset(dataset.calibration, dataset.plan), fused=not reference
    )
    kernel = kernel_for(recipe)
    _check_geometry(kernel, layout.height, layout.width)
    # one writer: a scan still writing it, or another process, is refused (dataset_lock)
    with WriterLock(dataset.path, "process") as lock:
        store = os.fspath(Path(dataset.path).resolve())
        mark = fingerprint(dataset, recipe)
        run = _Run(dataset, recipe, mark, progress, cancelled)

        # Connected before the old field is removed: an unreachable cluster leaves the dataset as it was.
        with Scheduler(scheduler) as runner:
            started = time.perf_counter()
            # a stopped float32 run (float16 had overflowed) continues as float32
            dtype = "float32" if not fresh and resumable(dataset, mark, "float32") is not None else "float16"
            summary = run(FieldTarget(store, dtype), runner, fresh=fresh)
            resumed = run.resumed
            peak = float(summary[..., 0].max(initial=0.0))
            reason = (
                "largest |R| fits float16" if dtype == "float16" else "float16 overflowed (a stopped run)"
            )
            if not peak <= FLOAT16_MAX and dtype == "float16":
                dtype = "float32"
                reason = f"largest |R| {peak:.4g} 1/sr overflows float16 (max {FLOAT16_MAX:g})"
                summary = run(FieldTarget(store, dtype), runner, fresh=True)
                resumed = 0
            seconds = time.perf_counter() - started

        blocks = math.prod(dataset.layout.blocks)
        raw_bytes = int(dataset.frames.nbytes) + (int(dataset.dark.nbytes) if dataset.dark is not None else 0)
        raw_bytes = raw_bytes * (blocks - resumed) // blocks
        result = _summary(dataset, kernel, summary, dtype=dtype, seconds=seconds, raw_bytes=raw_bytes)
        result["resumed_blocks"] = resumed
        # task seconds, summed over the threads or workers (docs/processing.md, "Where the time goes")
        result["stage_seconds"] = {stage: round(t, 6) for stage, t in run.stage_seconds.items()}
        result["notes"] = [*lock.notes, *runner.notes]
        attrs = _field_attrs(
            dataset, kernel, scheduler=runner.name, dtype=dtype, reason=reason, result=result
        )
        zarr.open_group(store, mode="r+")["field"].attrs.update(attrs)
        reopened = Dataset.open(Path(path))
        started = time.perf_counter()
        for writer in PREVIEW_WRITERS:
            writer(reopened)
        result["preview_seconds"] = round(time.perf_counter() - started, 3)
        return result


def _check_processable(dataset: Dataset) -> None:
    layout = dataset.layout
    if np.dtype(layout.dtype) not in (np.uint8, np.uint16):
        raise InputError(
            f"{dataset.path}: raw frames of dtype {layout.dtype} cannot be processed (uint8 or uint16)"
        )
    eight_bit = np.dtype(layout.dtype) == np.uint8
    depth = dataset.calibration.get("camera", {}).get("bit_depth")
    if eight_bit != (depth == 8):
        raise InputError(
            f"{dataset.path}: the raw frames are {'8' if eight_bit else '16'}-bit but the calibration's "
            f"camera.bit_depth is {depth}: they do not come from the same camera"
        )
    if eight_bit and not dataset.calibration["camera"].get("response"):
        raise InputError(
            f"{dataset.path}: 8-bit frames come from a camera with a non-linear response, and the dataset's "
            "calibration has none (camera.response): measure it with the calibration's response step "
            "(`dualstage calibrate`, or the calibration wizard) and scan with that calibration "
            "(`dualstage scan --calibration FILE`)"
        )
    lost = journal_problems(dataset)
    if lost:
        raise InputError(
            f"{dataset.path}: {lost[0]}: restore it from a copy of the dataset, or run "
            f"`dualstage verify --repair {dataset.path}` to rebuild it from the chunks on disk"
        )
    # Deleted, emptied or truncated chunks, from their sizes and headers; a changed byte is found when its
    # chunk is read (its checksum), below. A finished field is about to be replaced: nothing is removed
    # before every raw chunk is known sound.
    refuse_damaged(dataset.path, RAW_ARRAYS, quick=field_state(dataset.path) != "processed")
    if not dataset.is_complete():
        nbr, nbc = layout.blocks
        total = layout.exposures * nbr * nbc
        missing = len(dataset.missing_blocks())
        darks = len(dataset.missing_darks())
        also = f" and {darks} of {layout.exposures} dark-frame sets" if darks else ""
        raise InputError(
            f"{dataset.path}: the scan is incomplete ({missing} of {total} blocks{also} missing); "
            f"finish it with `dualstage scan --resume {dataset.path}`"
        )


def _dark_use(dataset: Dataset, kernel: FieldKernel) -> str:
    if kernel.response is not None:
        return "not used: 8-bit codes are linear through camera.response, black 0"
    return "subtracted (mean per exposure)" if dataset.dark is not None else "none: black level"


def _check_geometry(kernel: FieldKernel, height: int, width: int) -> None:
    if kernel.valid.shape != (height, width):
        raise InputError(
            f"calibration: fisheye.width x height is {kernel.valid.shape[1]} x {kernel.valid.shape[0]}, "
            f"the frames are {width} x {height}"
        )


def _prepare_field(dataset: Dataset, kernel: FieldKernel, dtype: str, mark: str) -> None:
    """(Re)create ``field/`` with empty arrays chunked by block, its texel tables and the empty record of
    the blocks done (``field_resume``)."""
    layout = dataset.layout
    root = zarr.open_group(os.fspath(dataset.path), mode="r+")
    if "field" in root:
        del root["field"]
    group = root.create_group("field")
    n = kernel.texels
    br, bc = (int(b) for b in layout.block)
    compressors = checksummed(zarr.codecs.BloscCodec(cname="lz4", clevel=1, shuffle="shuffle"))
    group.create_array(
        "reflectance",
        shape=(layout.rows, layout.cols, n, 3),
        chunks=(br, bc, n, 3),
        dtype=dtype,
        compressors=compressors,
        fill_value=0,
    )
    group.create_array(
        "clipped",
        shape=(layout.rows, layout.cols, n),
        chunks=(br, bc, n),
        dtype=bool,
        compressors=compressors,
        fill_value=False,
    )
    rows, cols = np.nonzero(kernel.valid)
    texels = np.stack([rows, cols], axis=-1).astype(np.int32)
    group.create_array("texels", data=texels, chunks=texels.shape, compressors=checksummed())
    omega = kernel.solid_angle[kernel.valid].astype(np.float64)
    group.create_array("solid_angle", data=omega, chunks=omega.shape, compressors=checksummed())
    create_record(group, dataset, mark, dtype)


class _Run:
    """Processes the blocks a field still needs into it, recording each as it is stored."""

    def __init__(
        self,
        dataset: Dataset,
        recipe: FieldRecipe,
        mark: str,
        progress: Progress | None,
        cancelled: Callable[[], bool] | None,
    ) -> None:
        self.dataset, self.recipe, self.mark = dataset, recipe, mark
        self.progress, self.cancelled = progress, cancelled
        self.resumed = 0  # blocks an earlier, stopped run had stored
        #: Task seconds of each stage (``stage_clock.STAGES``) over the blocks this run processed.
        self.stage_seconds = dict.fromkeys(STAGES, 0.0)

    def __call__(self, target: FieldTarget, runner: Scheduler, *, fresh: bool) -> Summary:
        """The per-pixel summary ``(R, C, S)`` of every block, once all are stored."""
        dataset = self.dataset
        record = None if fresh else resumable(dataset, self.mark, target.dtype)
        if record is None:
            _prepare_field(dataset, kernel_for(self.recipe), target.dtype, self.mark)
            record = record_of(dataset)
        done = record.done
        todo = [(int(i), int(j)) for i, j in zip(*np.nonzero(~done), strict=True)]
        total = int(done.size)
        self.resumed = count = total - len(todo)
        if self.progress is not None:
            self.progress(count, total)  # the bar shows its total (and what was done) from the start

        def stored(i: int, j: int, summary: Summary) -> None:
            nonlocal count
            if not (Path(dataset.path) / "zarr.json").is_file():  # marking would make a folder there
                raise InputError(f"{dataset.path}: the dataset was removed while it was being processed")
            record.mark(i, j, summary[..., : len(SUMMARY)])
            for k, stage in enumerate(STAGES):
                self.stage_seconds[stage] += float(summary[..., len(SUMMARY) + k].sum())
            count += 1
            if self.progress is not None:
                self.progress(count, total)

        if self.cancelled is not None and self.cancelled():
            raise ProcessingCancelled(dataset.path, count, total)
        try:
            with reading(dataset.path, RAW_ARRAYS):
                runner.compute_blocks(block_graph(dataset, self.recipe, target), todo, stored, self.cancelled)
        except ProcessingStopped:
            raise ProcessingCancelled(dataset.path, count, total) from None
        return record.summary()


def _summary(
    dataset: Dataset,
    kernel: FieldKernel,
    summary: np.ndarray[Any, np.dtype[np.float64]],
    *,
    dtype: str,
    seconds: float,
    raw_bytes: int,
) -> dict[str, Any]:
    layout = dataset.layout
    l_avg = summary[..., 2:5]
    return {
        "dataset": os.fspath(dataset.path),
        "blocks": math.prod(layout.blocks),
        "scan_pixels": int(layout.rows * layout.cols),
        "exposures": int(layout.exposures),
        "texels": kernel.texels,
        "measured_texels": int(kernel.measured.sum()),
        "dtype": dtype,
        "peak_per_sr": float(summary[..., 0].max(initial=0.0)),
        "clipped_texels": int(summary[..., 1].sum()),
        "scan_pixels_with_clipping": int(np.count_nonzero(summary[..., 1])),
        "l_avg_dn_per_s": {"min": l_avg.min(axis=(0, 1)).tolist(), "max": l_avg.max(axis=(0, 1)).tolist()},
        "raw_bytes": raw_bytes,
        "seconds": round(seconds, 3),
        "raw_mb_per_s": round(raw_bytes / 1e6 / seconds, 2) if seconds > 0 else None,
    }


def _field_attrs(
    dataset: Dataset,
    kernel: FieldKernel,
    *,
    scheduler: str,
    dtype: str,
    reason: str,
    result: dict[str, Any],
) -> dict[str, Any]:
    calib = kernel.calibration
    try:
        version = metadata.version("dualstage")
    except metadata.PackageNotFoundError:
        version = "0+unknown"
    return {
        "units": "1/sr",
        "software_version": version,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "scheduler": scheduler,
        "dtype": dtype,
        "dtype_reason": reason,
        "calibration": calib.to_dict(),
        "gain": float(dataset.plan.get("gain", 1.0)),
        "laser_power_w": float(dataset.plan["laser_power_w"]),
        "dark_frames": _dark_use(dataset, kernel),
        "masks": {
            "texels": "fisheye.valid_mask of the calibration's fisheye, row-major",
            "ports": [p.name for p in calib.ports()],
            "port_texels": int((kernel.port & kernel.valid).sum()),
            "object_radius": float(calib.sphere.object_radius),
            "object_texels": int((kernel.hidden & kernel.valid & ~kernel.port).sum()),
            "unmeasured": "port and object texels are 0 (no measurement of those directions)",
        },
        "summary": {k: result[k] for k in ("peak_per_sr", "clipped_texels", "scan_pixels_with_clipping")},
    }
