"""The reflectance field ``dualstage bench relight`` measures on: exact, from the virtual stage, in memory.

A 200 x 200 scan at a 256 x 256 fisheye holds 40 000 x 49 000 texels x 3 channels: 11.8 GB as float16,
about half this machine's memory, which is why 256 is the largest fisheye the benchmark uses here. Rather
than simulate and HDR-merge 120 000 camera frames, each scan pixel takes the stage's exact reflectance
function of its galvo command (``extras["truth"]``: what a noiseless scan records), laid out as
``dualstage process`` writes ``field/``: every texel of ``fisheye.valid_mask`` in row-major order, zero
where the calibration measures nothing (ports, the wall the object hides).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from dualstage.instrument.calibration import Calibration, calibration_from_dict
from dualstage.instrument.field_kernel import FieldKernel, FieldRecipe
from dualstage.instrument.plugin import PluginKind
from dualstage.instrument.registry import PluginRegistry
from dualstage.instrument.scan_plan import ScanPlan

#: The default stage's image circle at 384 px, scaled to the benchmark's fisheye size.
CIRCLE_384 = {"cx": 193.6, "cy": 190.8, "radius": 187.5}
SPAN = 12000  # command units: the default scan region, the ball and the wall around it


@dataclass(frozen=True)
class BenchField:
    """A field and what relighting it needs.

    Attributes
    ----------
    reflectance : ndarray of float16, shape (R * C, N, 3)
        1/sr, scan pixels row-major (row 0 at the top).
    texels : ndarray of int, shape (N, 2)
        Each texel's fisheye (row, col).
    solid_angle : ndarray, shape (N,)
        Steradians.
    calibration : Calibration
        The stage's true calibration (its fisheye is the field's).
    rows, cols : int
    seconds : float
        Time to generate it.
    """

    reflectance: NDArray[np.float16]
    texels: NDArray[np.int64]
    solid_angle: NDArray[np.float64]
    calibration: Calibration
    rows: int
    cols: int
    seconds: float


def stage_options(scene: str, fisheye: int, seed: int) -> dict[str, Any]:
    """The virtual stage's options: ``scene`` with its camera at ``fisheye`` pixels a side."""
    scale = fisheye / 384.0
    camera = {"width": fisheye, "height": fisheye, **{k: v * scale for k, v in CIRCLE_384.items()}}
    return {"scene": scene, "seed": seed, "overrides": {"camera": camera}}


def exact_field(scene: str, *, rows: int, cols: int, fisheye: int, seed: int = 0) -> BenchField:
    """Generate the field (module docstring); a progress bar on stderr."""
    import time  # noqa: PLC0415

    started = time.perf_counter()
    registry = PluginRegistry()
    options = stage_options(scene, fisheye, seed)
    instrument = registry.build_instrument("virtual-stage", options={"virtual-stage": options})
    spec = registry.spec("virtual-stage", PluginKind.INSTRUMENT)
    calibration = calibration_from_dict(spec.extras["calibration"](instrument))
    source = spec.extras["truth"](instrument.describe())
    plan = ScanPlan.model_validate(
        {"rows": rows, "cols": cols, "region": {"x_min": -SPAN, "x_max": SPAN, "y_min": -SPAN, "y_max": SPAN}}
    )
    kernel = FieldKernel(FieldRecipe(json.dumps(calibration.to_dict()), 1.0, float(plan.laser_power_w)))
    valid, measured = kernel.valid, kernel.measured
    commands = plan.commands().reshape(-1, 2)
    out = np.zeros((commands.shape[0], int(valid.sum()), 3), dtype=np.float16)
    for p, (x, y) in enumerate(tqdm(commands, desc=f"field ({scene})", unit="px", file=sys.stderr)):
        values = source.reflectance_function(float(x), float(y))[valid]
        values[~measured] = 0.0
        out[p] = values
    vr, vc = np.nonzero(valid)
    return BenchField(
        reflectance=out,
        texels=np.stack([vr, vc], axis=-1).astype(np.int64),
        solid_angle=kernel.solid_angle[valid].astype(np.float64),
        calibration=calibration,
        rows=rows,
        cols=cols,
        seconds=time.perf_counter() - started,
    )
