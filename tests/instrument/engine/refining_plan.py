"""A plan that decides from the data it read: a 1-D refinement along one scan row, on the engine.

It scans every ``COARSE``-th column of a one-row plan, then, until ``budget`` points are taken, reads
back the frames of the measured columns and takes the column halfway between the neighbouring pair whose
frames differ most (the sum of absolute differences, ties to the left). Every decision is a function of
what is on disk, so a run killed at any point and resumed chooses the same columns: the plan starts from
the dataset's done blocks. Run as a script (``python refining_plan.py DATASET``) it creates or resumes
that dataset on the virtual stage (the kill test's subprocess).
"""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np

from dualstage.instrument.calibration import Calibration, calibration_from_dict
from dualstage.instrument.dataset import Dataset, Layout
from dualstage.instrument.engine import messages as m
from dualstage.instrument.engine.engine import RunEngine
from dualstage.instrument.engine.plan import Messages, Plan
from dualstage.instrument.instrument import Instrument
from dualstage.instrument.plans.raster_scan import QuickLevel, acquire_block
from dualstage.instrument.scan_plan import ScanPlan
from dualstage.instrument.scan_runner import quick_level
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage
from dualstage.plugins.virtual_stage.true_calibration import calibration_for

CAMERA = {"width": 48, "height": 48, "cx": 24.3, "cy": 23.8, "radius": 22.5}
COLUMNS = 33
COARSE = 8
BUDGET = 12
#: A row across the glossy ball's silhouette and highlight: frames change fast at its edges.
PLAN = ScanPlan(
    rows=1,
    cols=COLUMNS,
    block=(1, 1),
    exposures=(0.01,),
    dark_frames=0,
    region={"x_min": -12000, "x_max": 12000, "y_min": -400, "y_max": 400},
)


def refine(dataset: Dataset, level: QuickLevel, budget: int = BUDGET) -> Plan[list[int]]:
    """The plan; its result is the columns measured, in the order they were chosen."""
    done = {bj for _, _, bj in dataset.done_blocks()}
    messages = _refine(dataset.layout, level, done, budget)
    return Plan("refine a row", messages, points_total=budget, points_done=len(done), resuming=bool(done))


def _refine(layout: Layout, level: QuickLevel, done: set[int], budget: int) -> Messages[list[int]]:
    yield m.Beam(on=True, power_w=PLAN.laser_power_w)
    order: list[int] = []

    def take(col: int) -> Messages[None]:
        if col not in done:
            yield m.Checkpoint()
            yield from acquire_block(PLAN, layout, level, (0, col), [0])
            done.add(col)
        order.append(col)

    for col in range(0, COLUMNS, COARSE):
        yield from take(col)
    energy: dict[int, np.ndarray] = {}
    while len(order) < budget:
        measured = sorted(order)
        for col in measured:
            if col not in energy:  # read back what the plan asked for: the frame on disk
                block = yield m.ReadBlock(0, 0, col)
                energy[col] = np.asarray(block[0, 0], dtype=np.float64)
        gaps = [(a, b) for a, b in itertools.pairwise(measured) if b - a > 1]
        if not gaps:
            break
        a, b = max(gaps, key=lambda g: (float(np.abs(energy[g[0]] - energy[g[1]]).sum()), -g[0]))
        yield from take((a + b) // 2)
    return order


def stage() -> tuple[Instrument, Calibration]:
    instrument = build_virtual_stage(stage_config({"scene": "glossy-sphere", "seed": 5, "camera": CAMERA}))
    return instrument, calibration_from_dict(calibration_for(instrument))


def open_or_create(path: Path, instrument: Instrument, calibration: Calibration) -> Dataset:
    if (path / "journal.jsonl").exists():
        return Dataset.open(path, writable=True)
    layout = Layout(
        exposures=1,
        rows=1,
        cols=COLUMNS,
        height=CAMERA["height"],
        width=CAMERA["width"],
        block=(1, 1),
        exposure_times=PLAN.exposures,
    )
    c = PLAN.commands()
    rays = calibration.rays(c[..., 0], c[..., 1])
    return Dataset.create(
        path,
        layout,
        plan=PLAN.to_dict(),
        instrument=instrument.describe(),
        calibration=calibration.to_dict(),
        rays=rays,
    )


def main(path: Path) -> list[int]:
    instrument, calibration = stage()
    dataset = open_or_create(path, instrument, calibration)
    with instrument:
        return RunEngine(instrument, dataset=dataset).run(refine(dataset, quick_level(calibration)))


if __name__ == "__main__":
    print(main(Path(sys.argv[1])))
