"""``dualstage bench process``: raw MB/s through ``process`` on the threaded scheduler and on a local cluster.

Each dataset is written straight into the dataset layout from a fast source: the virtual stage (from the
registry, at a small camera size) records a bracket at a few scan points, and every scan pixel of the
dataset takes one of those brackets in turn. Processing costs the same whatever the frames show, so this
measures the pipeline (reading, decompressing, HDR merge, bounce light, writing the field), not the
simulator. Both schedulers process the same datasets, after one untimed pass over the smallest (thread
pools, the workers' imports and per-process maps); the JSON has raw MB/s for each size and scheduler. The
cluster's workers start without dask's default ``MALLOC_TRIM_THRESHOLD_`` (docs/processing.md).

``one_thread`` is the same processing on one thread (Dask's synchronous scheduler) and ``thread_scaling``
the threaded rate over it: what the machine's cores give the threads, the ceiling of a cluster's scaling on
the same machine. ``--workers 1,2`` runs the cluster once per count: ``cluster_by_workers`` and ``scaling``
(each count's rate over one worker's); ``cluster`` is the last count's. Beside each ``raw_mb_per_s``:
``read_raw_mb_per_s``, the same scheduler reading and decompressing ``raw/frames`` alone (a sum of every
chunk, in the same run), and ``ratio_to_read``, process over read: how near the disk and the decompressor
processing runs. ``stage_seconds``: the task seconds of each stage (read, merge, bounce light, map, write),
summed over the threads or workers; ``preview_seconds``: the preview cache written after the field (part of
``process``, not of ``seconds`` nor ``raw_mb_per_s``). ``--reference`` also times the numpy reference chain
on threads (``reference_to_fused``). ``paper_scan_minutes``: a 200 x 200 scan of 4 exposures at the
benchmark's frame size, at the largest dataset's threaded rate; ``paper_scan_minutes_with_preview`` adds
the preview cache at the largest dataset's ``preview_ms_per_scan_pixel``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import psutil
from tqdm import tqdm

from dualstage.instrument.calibration import calibration_from_dict
from dualstage.instrument.engine.engine import RunEngine
from dualstage.instrument.instrument import Instrument
from dualstage.instrument.plans.point_brackets import point_brackets
from dualstage.instrument.plugin import PluginKind
from dualstage.instrument.registry import PluginRegistry
from dualstage.instrument.scan_plan import ScanPlan

from .progress_bar import progress_bar

if TYPE_CHECKING:
    from dualstage.instrument.dataset import Dataset

SPAN = 12000  # command units: the default ball and some wall around it
POINTS = 4  # distinct brackets the source records


def register(names: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``bench process`` to the ``bench`` sub-commands."""
    parser = names.add_parser(
        "process",
        help="raw MB/s through dualstage process, threaded and on a local 2-worker cluster",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--camera", type=int, default=192, help="fisheye size in pixels (default 192)")
    parser.add_argument(
        "--grids", default="8,16", help="scan pixels a side of each dataset, comma-separated (default 8,16)"
    )
    parser.add_argument(
        "--workers",
        default="2",
        help="local cluster workers, comma-separated for a sweep (default 2; e.g. 1,2 for the scaling)",
    )
    parser.add_argument("--keep", type=Path, help="keep the datasets in this folder (default: a temp dir)")
    parser.add_argument(
        "--reference", action="store_true", help="also time the numpy reference chain on threads"
    )
    parser.set_defaults(func=run)


def _grids(text: str) -> list[int]:
    try:
        values = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ValueError(f"--grids: expected comma-separated integers, got {text!r}") from None
    if not values or any(not 2 <= v <= 256 for v in values):
        raise ValueError(f"--grids: every size must be between 2 and 256, got {text!r}")
    return values


def _source(instrument: Instrument, plan: ScanPlan) -> list[tuple[np.ndarray, np.ndarray]]:
    """Brackets (frames (E, H, W, 3), exposures (E,)) at ``POINTS`` scan points across the region."""
    xs = [round(-SPAN + 2 * SPAN * (k + 0.5) / POINTS) for k in range(POINTS)]
    with instrument:
        return RunEngine(instrument).run(
            point_brackets([(x, x // 2) for x in xs], plan.exposures, power_w=plan.laser_power_w)
        )


def _write(path: Path, grid: int, source: dict[str, Any]) -> Dataset:
    from dualstage.instrument.dataset import TELEMETRY, Dataset, Layout  # noqa: PLC0415 (1 s to load)

    plan: ScanPlan = source["plan"].model_copy(update={"rows": grid, "cols": grid})
    commands = plan.commands().astype(np.float64)
    rays = calibration_from_dict(source["calibration"]).rays(commands[..., 0], commands[..., 1])
    brackets = source["brackets"]
    height, width, _ = brackets[0][0].shape[1:]
    layout = Layout(
        exposures=len(plan.exposures),
        rows=grid,
        cols=grid,
        height=height,
        width=width,
        block=plan.block,
        dark_frames=0,
        exposure_times=plan.exposures,
        dtype="uint16",
        bracket="point",
    )
    dataset = Dataset.create(
        path,
        layout,
        plan=plan.to_dict(),
        instrument=source["description"],
        calibration=source["calibration"],
        rays=rays,
    )
    nbr, nbc = layout.blocks
    for bi in range(nbr):
        for bj in range(nbc):
            rb, cb = layout.block_shape(bi, bj)
            pick = [brackets[(bi * nbc + bj + k) % POINTS] for k in range(rb * cb)]
            for e in range(layout.exposures):
                frames = np.stack([b[0][e] for b in pick]).reshape(rb, cb, height, width, 3)
                telemetry = {
                    name: np.zeros((rb, cb, *tail), dtype=dtype)
                    for name, (dtype, tail, _) in TELEMETRY.items()
                }
                telemetry["exposure"][...] = np.asarray([b[1][e] for b in pick]).reshape(rb, cb)
                dataset.write_block(e, bi, bj, frames, telemetry)
    return dataset


def _timed(
    path: Path, scheduler: str | None, label: str, *, warm_up: Path | None = None, reference: bool = False
) -> dict[str, Any]:
    from dualstage.instrument.process_dataset import process_dataset  # noqa: PLC0415 (1 s to load)

    if warm_up is not None:  # thread pools, workers' imports and per-process maps: not the pipeline
        process_dataset(warm_up, scheduler=scheduler, reference=reference)

    with progress_bar(label, "block", leave=False) as progress, _PeakRss() as rss:
        summary = process_dataset(path, scheduler=scheduler, progress=progress, reference=reference)
    timed = {
        "seconds": summary["seconds"],
        "raw_mb_per_s": summary["raw_mb_per_s"],
        "stage_seconds": summary["stage_seconds"],
        "preview_seconds": summary["preview_seconds"],
    }
    if scheduler is None:  # the threads run in this process; a cluster's workers are other processes
        timed["peak_rss_mb"] = rss.peak_mb
    if not reference:
        read = _read_rate(path, scheduler)
        timed |= {"read_raw_mb_per_s": read, "ratio_to_read": round(summary["raw_mb_per_s"] / read, 3)}
    return timed


class _PeakRss:
    """This process's largest resident memory while the block runs, MB, sampled every 10 ms (the kernel's
    high-water mark cannot be reset between runs; a sample of a later run cannot be lower than what the
    allocator still holds from an earlier one, so a peak that grows with the scan still shows)."""

    def __init__(self) -> None:
        self.peak_mb = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)

    def __enter__(self) -> _PeakRss:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _sample(self) -> None:
        process = psutil.Process()
        while True:
            self.peak_mb = max(self.peak_mb, round(process.memory_info().rss / 1e6, 1))
            if self._stop.wait(0.01):
                return


def _read_rate(path: Path, scheduler: str | None) -> float:
    """MB/s of reading and decompressing ``raw/frames`` (summing every chunk) on ``scheduler`` (None:
    threads, ``"sync"``: one thread, else a cluster's address)."""
    import dask.array as da  # noqa: PLC0415

    frames = da.from_zarr(str(path / "raw" / "frames"))  # type: ignore[no-untyped-call]
    started = time.perf_counter()
    if scheduler in {None, "sync"}:
        frames.sum(dtype=np.uint64).compute(scheduler="threads" if scheduler is None else "synchronous")
    else:
        from distributed import Client  # noqa: PLC0415

        with Client(scheduler) as client:  # type: ignore[no-untyped-call]
            client.compute(frames.sum(dtype=np.uint64)).result()
    return round(float(frames.nbytes) / 1e6 / (time.perf_counter() - started), 1)


def run(args: argparse.Namespace) -> int:
    """Write the datasets, process each threaded and on the cluster, print the JSON summary."""
    grids = _grids(args.grids)
    if not 32 <= args.camera <= 1024:
        raise ValueError(f"--camera must be between 32 and 1024 pixels, got {args.camera}")
    try:
        workers = [int(part) for part in str(args.workers).split(",") if part.strip()]
    except ValueError:
        raise ValueError(f"--workers: expected comma-separated integers, got {args.workers!r}") from None
    if not workers or any(not 1 <= n <= 64 for n in workers):
        raise ValueError(f"--workers must be between 1 and 64 each, got {args.workers}")
    size = args.camera
    camera = {
        "width": size,
        "height": size,
        "cx": size / 2 + 0.4,
        "cy": size / 2 - 0.4,
        "radius": size / 2 - 2,
    }
    registry = PluginRegistry()
    options = {"scene": "glossy-sphere", "overrides": {"camera": camera}}
    instrument = registry.build_instrument("virtual-stage", options={"virtual-stage": options})
    calibration = registry.spec("virtual-stage", PluginKind.INSTRUMENT).extras["calibration"](instrument)
    plan = ScanPlan.model_validate({"exposures": (2e-6, 6e-5, 2e-3), "block": (4, 4), "dark_frames": 0})
    description = instrument.describe()
    description.setdefault("plugins", {}).setdefault("instrument", {})["options"] = options
    source = {
        "plan": plan,
        "calibration": calibration,
        "description": description,
        "brackets": _source(instrument, plan),
    }
    root = args.keep or Path(tempfile.mkdtemp(prefix="dualstage-bench-"))
    results: list[dict[str, Any]] = []
    try:
        paths = []
        for grid in tqdm(grids, desc="writing datasets", unit="dataset", file=sys.stderr, leave=False):
            path = root / f"bench-{grid}x{grid}"
            if path.exists():
                shutil.rmtree(path)
            dataset = _write(path, grid, source)
            paths.append(path)
            results.append(
                {"grid": grid, "frames": dataset.layout.frame_count, "raw_mb": dataset.frames.nbytes / 1e6}
            )
        warm: Path | None = paths[0]
        for path, row in zip(paths, results, strict=True):
            row["threads"] = _timed(path, None, f"threads {row['grid']}x{row['grid']}", warm_up=warm)
            # one thread: what two threads gain on this machine, the ceiling of the cluster's scaling
            row["one_thread"] = _timed(path, "sync", f"one thread {row['grid']}x{row['grid']}")
            row["thread_scaling"] = round(
                row["threads"]["raw_mb_per_s"] / row["one_thread"]["raw_mb_per_s"], 3
            )
            if args.reference:
                label = f"reference {row['grid']}x{row['grid']}"
                row["threads_reference"] = _timed(path, None, label, warm_up=warm, reference=True)
                row["reference_to_fused"] = round(
                    row["threads_reference"]["seconds"] / row["threads"]["seconds"], 2
                )
            warm = None
        import dask  # noqa: PLC0415 (dask and distributed: slow to load, used here only)
        from distributed import LocalCluster  # noqa: PLC0415

        from dualstage.instrument.field_graph import TRIM_VARIABLE  # noqa: PLC0415

        # Workers without dask's default glibc trim setting, which makes processing 4-5x slower
        # (docs/processing.md, "On a cluster").
        untrimmed = {f"distributed.nanny.pre-spawn-environ.{TRIM_VARIABLE}": None}
        cluster_start = 0.0
        for count in workers:  # the last count is the "cluster" of each row
            started = time.perf_counter()
            with (
                dask.config.set(untrimmed),
                LocalCluster(  # type: ignore[no-untyped-call]  # distributed leaves its __init__ unannotated
                    n_workers=count, threads_per_worker=1, dashboard_address=None, processes=True
                ) as cluster,
            ):
                cluster_start = time.perf_counter() - started
                warm = paths[0]
                for path, row in zip(paths, results, strict=True):
                    label = f"cluster of {count} {row['grid']}x{row['grid']}"
                    timed = _timed(path, cluster.scheduler_address, label, warm_up=warm)
                    row.setdefault("cluster_by_workers", {})[str(count)] = timed
                    row["cluster"] = timed
                    warm = None
        for row in results:
            by = row["cluster_by_workers"]
            if "1" in by:  # each count's rate over one worker's
                row["scaling"] = {
                    n: round(t["raw_mb_per_s"] / by["1"]["raw_mb_per_s"], 3) for n, t in by.items()
                }
    finally:
        if args.keep is None:
            shutil.rmtree(root, ignore_errors=True)
    paper = 200 * 200 * 4 * size * size * 3 * 2  # bytes: 200 x 200 points, 4 exposures, 16-bit RGB
    preview_ms = 1e3 * results[-1]["threads"]["preview_seconds"] / results[-1]["grid"] ** 2
    print(
        json.dumps(
            {
                "benchmark": "process",
                "frame_shape": [size, size, 3],
                "exposures": len(plan.exposures),
                "block": list(plan.block),
                "cluster_workers": workers[-1],
                "cluster_threads_per_worker": 1,
                "cluster_worker_environment": f"{TRIM_VARIABLE} unset",
                "cluster_start_seconds": round(cluster_start, 2),
                "datasets": [{**r, "raw_mb": round(r["raw_mb"], 1)} for r in results],
                "cluster_to_threads": [
                    round(r["cluster"]["raw_mb_per_s"] / r["threads"]["raw_mb_per_s"], 3) for r in results
                ],
                "paper_scan_minutes": round(paper / 1e6 / results[-1]["threads"]["raw_mb_per_s"] / 60, 1),
                # the preview's time grows with the scan pixels (two Haar transforms a pixel, whatever
                # the budget): the largest dataset's per pixel, times 40 000
                "preview_ms_per_scan_pixel": round(preview_ms, 2),
                "paper_scan_minutes_with_preview": round(
                    paper / 1e6 / results[-1]["threads"]["raw_mb_per_s"] / 60 + preview_ms * 200 * 200 / 6e4,
                    1,
                ),
                "paper_scan_gb": round(paper / 1e9, 1),
            }
        )
    )
    return 0
