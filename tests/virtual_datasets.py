"""Small datasets recorded from the virtual stage for processing tests (a helper module, not a test).

``record(path, ...)`` moves the virtual galvo, sets exposures and grabs through the device interfaces, and
writes the frames, dark frames and telemetry into the dataset layout (``Dataset.create``/``write_block``)
with the stage's true calibration, as ``dualstage scan`` would. ``skip`` leaves blocks out (an incomplete
scan).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dualstage.instrument.calibration import calibration_from_dict
from dualstage.instrument.dataset import TELEMETRY, Dataset, Layout
from dualstage.instrument.scan_plan import ScanPlan
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage
from dualstage.plugins.virtual_stage.true_calibration import calibration_for
from dualstage.plugins.virtual_stage.truth import StageTruth

#: A 112 px camera with the default optics' off-centre circle, roll and radial deviation.
CAMERA = {"width": 112, "height": 112, "cx": 56.4, "cy": 55.6, "radius": 54.0}
#: The ball (radius 0.16) and the wall beside it: a 3 x 3 grid has the ball in the middle column and row
#: and wall spots (rays that miss) at the four corners.
REGION = {"x_min": -16000, "x_max": 16000, "y_min": -16000, "y_max": 16000}
EXPOSURES = (2e-6, 6e-5, 2e-3)


def record(
    path: Path,
    *,
    scene: str = "diffuse-sphere",
    rows: int = 3,
    cols: int = 3,
    block: tuple[int, int] = (2, 2),
    exposures: tuple[float, ...] = EXPOSURES,
    dark_frames: int = 1,
    power_w: float = 0.005,
    gain: float = 1.0,
    seed: int = 3,
    camera: dict[str, Any] | None = None,
    skip: tuple[tuple[int, int, int], ...] = (),
    stage: dict[str, Any] | None = None,
    calibration: dict[str, Any] | None = None,
) -> tuple[Dataset, StageTruth]:
    """Record a scan into a new dataset at ``path``; returns it and the stage's ground truth.

    ``stage`` holds further virtual-stage keys (its ``camera`` and ``galvo`` tables merged over the ones
    here); ``calibration`` is embedded instead of the stage's true one (a measured calibration)."""
    extra = dict(stage or {})
    config = stage_config(
        {
            **extra,
            "scene": scene,
            "seed": seed,
            "camera": {**CAMERA, **(camera or {}), **extra.get("camera", {})},
            # the truth is evaluated at the commands themselves
            "galvo": {**extra.get("galvo", {}), "jitter_units": 0.0},
        }
    )
    instrument = build_virtual_stage(config)
    plan = ScanPlan.model_validate(
        {
            "rows": rows,
            "cols": cols,
            "region": REGION,
            "exposures": exposures,
            "bracket": "point",
            "laser_power_w": power_w,
            "gain": gain,
            "dark_frames": dark_frames,
            "block": block,
        }
    )
    if calibration is None:
        calibration = calibration_for(instrument)
    commands = plan.commands()
    rays = calibration_from_dict(calibration).rays(commands[..., 0], commands[..., 1])
    description = instrument.describe()
    description["plugins"] = {"instrument": {"name": "virtual-stage", "version": "test", "options": {}}}
    height, width, _ = instrument.camera.shape
    layout = Layout(
        exposures=len(exposures),
        rows=rows,
        cols=cols,
        height=height,
        width=width,
        block=block,
        dark_frames=dark_frames,
        exposure_times=exposures,
        dtype="uint8" if instrument.camera.bit_depth == 8 else "uint16",
        bracket="point",
    )
    dataset = Dataset.create(
        path, layout, plan=plan.to_dict(), instrument=description, calibration=calibration, rays=rays
    )
    with instrument:
        instrument.camera.set_gain(gain)
        instrument.laser.set_power(power_w)
        for e, t in enumerate(exposures):
            if dark_frames:
                instrument.camera.set_exposure(t)
                dataset.write_dark(e, np.stack([instrument.camera.grab().image for _ in range(dark_frames)]))
        instrument.laser.set_enabled(True)
        nbr, nbc = layout.blocks
        for bi in range(nbr):
            for bj in range(nbc):
                _block(instrument, dataset, layout, commands, (bi, bj), skip=skip)
    return dataset, StageTruth(instrument.camera.rig.config, optics=instrument.camera.rig.optics)


def _block(instrument, dataset, layout, commands, where, *, skip) -> None:
    bi, bj = where
    rows, cols = layout.block_slices(bi, bj)
    shape = (rows.stop - rows.start, cols.stop - cols.start)
    frames = np.zeros((layout.exposures, *shape, layout.height, layout.width, 3), dtype=layout.dtype)
    telemetry = {
        name: np.zeros((layout.exposures, *shape, *tail), dtype=dtype)
        for name, (dtype, tail, _) in TELEMETRY.items()
    }
    for i in range(shape[0]):
        for j in range(shape[1]):
            x, y = (int(v) for v in commands[rows.start + i, cols.start + j])
            instrument.galvo.move(x, y)
            instrument.galvo.wait_settled()
            for e, t in enumerate(layout.exposure_times):
                instrument.camera.set_exposure(t)
                frame = instrument.camera.grab()
                frames[e, i, j] = frame.image
                telemetry["command"][e, i, j] = (x, y)
                telemetry["readback"][e, i, j] = instrument.galvo.position()
                telemetry["timestamp"][e, i, j] = frame.meta.timestamp
                telemetry["exposure"][e, i, j] = frame.meta.exposure
                telemetry["saturated"][e, i, j] = frame.meta.saturated_fraction
                telemetry["frame_index"][e, i, j] = frame.meta.index
                telemetry["attempts"][e, i, j] = 1
    for e in range(layout.exposures):
        if (e, bi, bj) not in skip:
            dataset.write_block(e, bi, bj, frames[e], {name: values[e] for name, values in telemetry.items()})
