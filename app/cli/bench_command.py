"""dualstage bench NAME: benchmarks, each printing one JSON object on stdout (progress goes to stderr).

``simulate``: the virtual stage's frame rate. It scans a GRID x GRID raster with a bracket of exposures at
every point through the same device interfaces a scan uses (move, wait until settled, set exposure, grab),
on the virtual-stage plugin from the registry, and reports the median frames per second over the rows,
and the time a 64 x 64 scan with 3 exposures would take at that rate.

``process``: raw MB/s through ``dualstage process`` at each dataset size, on threads, on one thread and on a
local ``dask.distributed`` cluster, with the seconds of each stage and of the preview (bench_process.py).

``ingest``: frames per second written durably into a dataset (``Dataset.write_block``), 8-bit and 12-bit,
beside the machine's plain write speed and the peak memory (bench_ingest.py); with ``--camera PLUGIN``,
frames grabbed from that camera plugin and written, with the frames it dropped (bench_camera_ingest.py).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from typing import Any

from tqdm import tqdm

from dualstage.instrument.engine.engine import RunEngine
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.plans.point_brackets import point_brackets
from dualstage.instrument.registry import PluginRegistry

from . import bench_ingest, bench_process, bench_relight

SIMULATE_SPAN = 12000  # command units: +-12000 spans the default 0.16-radius ball


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``bench`` command and its benchmarks."""
    parser = subparsers.add_parser(
        "bench",
        help="benchmarks; each prints one JSON object",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    names = parser.add_subparsers(dest="benchmark", metavar="NAME", required=True)
    simulate = names.add_parser(
        "simulate",
        help="frames per second of the virtual stage",
        description="Frames per second of the virtual stage through the device interfaces.",
    )
    simulate.add_argument("--scene", default="glossy-sphere", help="virtual scene (default glossy-sphere)")
    simulate.add_argument("--grid", type=int, default=16, help="scan points a side (default 16)")
    simulate.add_argument(
        "--exposures",
        default="0.0005,0.004,0.032",
        help="comma-separated exposure times in seconds, one bracket per point (default 0.0005,0.004,0.032)",
    )
    simulate.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    simulate.set_defaults(func=run_simulate)
    bench_ingest.add_parser(names)
    bench_process.register(names)
    bench_relight.register(names)


def _exposures(text: str) -> list[float]:
    try:
        values = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ValueError(f"--exposures: expected comma-separated seconds, got {text!r}") from None
    if not values or any(not v > 0 for v in values):
        raise ValueError(f"--exposures: expected positive seconds, got {text!r}")
    return values


def run_simulate(args: argparse.Namespace) -> int:
    """Scan the grid, time each row, print the JSON summary."""
    if not 2 <= args.grid <= 256:
        raise ValueError(f"--grid must be between 2 and 256, got {args.grid}")
    exposures = _exposures(args.exposures)
    registry = PluginRegistry()
    started = time.perf_counter()
    instrument = registry.build_instrument(
        "virtual-stage", options={"virtual-stage": {"scene": args.scene, "seed": args.seed}}
    )
    build_seconds = time.perf_counter() - started
    step = 2 * SIMULATE_SPAN / (args.grid - 1)
    commands = [
        (round(-SIMULATE_SPAN + col * step), round(SIMULATE_SPAN - row * step))
        for row in range(args.grid)
        for col in range(args.grid)
    ]
    row_fps: list[float] = []
    per_row = args.grid * len(exposures)
    bar = tqdm(total=args.grid, desc="simulating", unit="row", file=sys.stderr)
    row_start = time.perf_counter()

    def frame_taken(event: RunEvent) -> None:  # the engine's thread: times each row of the grid
        nonlocal row_start
        if event.frame is not None and event.points_done % per_row == 0:
            now = time.perf_counter()
            row_fps.append(per_row / (now - row_start))
            row_start = now
            bar.update(1)

    instrument.connect()
    try:
        total_start = row_start = time.perf_counter()
        plan = point_brackets(commands, exposures, keep=False, cols=args.grid)
        RunEngine(instrument, listener=frame_taken).run(plan)
        total = time.perf_counter() - total_start
    finally:
        bar.close()
        instrument.close()
    fps = statistics.median(row_fps)
    result: dict[str, Any] = {
        "benchmark": "simulate",
        "scene": args.scene,
        "frame_shape": list(instrument.camera.shape),
        "grid": args.grid,
        "exposures_s": exposures,
        "frames": args.grid * args.grid * len(exposures),
        "build_seconds": round(build_seconds, 3),
        "total_seconds": round(total, 3),
        "frames_per_second_median": round(fps, 2),
        "frames_per_second_min_row": round(min(row_fps), 2),
        "frames_per_second_max_row": round(max(row_fps), 2),
        "projected_64x64x3_seconds": round(64 * 64 * 3 / fps, 1),
        "note": "wall-clock speed of the simulator; the simulated instrument's own clock (exposures, "
        "frame-rate limit, moves) runs separately unless realtime = true",
    }
    print(json.dumps(result))
    return 0
