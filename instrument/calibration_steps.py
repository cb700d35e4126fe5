"""What the calibration's steps are to an operator and what each returns (``CalibrationRun`` runs them).

``STEPS`` lists every step in the order they run, with its title and what to do to the rig first;
``StepResult`` is what a step measured, for the file, the summary and the wizard's pictures and plots.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class CalibrationCancelled(RuntimeError):
    """The operator stopped a step (``CalibrationRun.cancel``); nothing it measured is kept."""


@dataclass(frozen=True)
class CalibrationSettings:
    """How the steps take their frames (seconds, watts, command units)."""

    dark_frames: int = 4
    response_ratio: float = 1.25  # 8-bit sweep step: at most the wall's own spread of radiance
    response_smoothness: float = 30.0  # Debevec-Malik's lambda (30: best over gamma 1.8-2.6, measured)
    lit_exposure_s: float = 0.02
    lit_frames: int = 4
    lit_command: tuple[int, int] = (0, 0)  # the resting beam: its spot is far from the laser port
    spot_exposure_s: float = 3e-7
    spot_power_w: float | None = None  # None: the laser's present power
    grid: int = 15
    grid_extent: int = 28000  # wider than the scan region: the fit's gains need the wall's curvature
    radial_terms: int = 2  # lens coefficients fitted with the laser frame (0: keep the nominal lens)


@dataclass(frozen=True)
class StepResult:
    """What a step measured: ``values`` (for the file), ``figures`` (residuals, counts), a picture
    (``image``, the frame the step fitted, black-subtracted, (H, W, 3)), its features ``(row, col,
    label)`` in continuous pixel coordinates, and the fit's residuals per feature (``residuals``, (K,),
    in ``residual_unit``, over ``residual_axis``) for a plot."""

    name: str
    values: dict[str, Any]
    figures: dict[str, float]
    lines: tuple[str, ...]
    image: FloatArray | None = None
    features: tuple[tuple[float, float, str], ...] = ()
    residuals: FloatArray | None = None
    residual_unit: str = ""
    residual_axis: str = "index, in the order the step measured them"  # what the residuals run over


@dataclass(frozen=True)
class CalibrationStep:
    """One step as an operator sees it: ``name`` (the ``CalibrationRun`` method and the key of
    ``results``), a short ``title``, and what to do to the rig before it runs (``instructions``)."""

    name: str
    title: str
    instructions: str


#: Every step in the order they run; ``CalibrationRun.steps()`` leaves out those a camera does not need.
STEPS = (
    CalibrationStep(
        "dark",
        "Dark frames",
        "Remove the object and close the sphere. The laser is switched off while the camera takes frames "
        "at the scan exposure: they give the black level and the read noise.",
    ),
    CalibrationStep(
        "response",
        "Camera response (8-bit cameras)",
        "Keep the sphere empty and closed. The laser rests on the wall and lights the sphere evenly while "
        "the camera sweeps its exposure from mostly dark to mostly clipped frames; the codes of the sweep "
        "give the camera's response, which turns every later frame into linear values. Keep the lights "
        "of the room and the laser power as they are until the sweep ends.",
    ),
    CalibrationStep(
        "fisheye",
        "Fisheye image circle",
        "Keep the sphere empty and closed. The laser rests on the wall and lights the sphere evenly; the "
        "image circle (centre and radius) is fitted to the lit edge and the roll to the laser port.",
    ),
    CalibrationStep(
        "laser_frame",
        "Laser frame",
        "Keep the sphere empty and closed. The galvo visits a grid of commands wider than any scan; each "
        "laser spot on the wall is found to a fraction of a pixel, and the two-mirror model, its pose and "
        "the lens's radial correction are fitted to them.",
    ),
    CalibrationStep(
        "sphere",
        "Sphere: flat field, albedo, radiometric scale",
        "Keep the sphere empty and closed. Frames of the evenly lit sphere give the vignetting; a bracket "
        "that holds the laser spot unclipped gives the wall's albedo and the scale of the direct spot. "
        "The laser power may be lowered.",
    ),
)
