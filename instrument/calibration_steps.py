"""What the calibration's steps are to an operator and what each returns (``CalibrationRun`` runs them).

``STEPS`` lists every step in the order they run, with its title and what to do to the rig first;
``StepResult`` is what a step measured, for the file, the summary and the wizard's pictures and plots;
``TOLERANCES`` are the figures each step is judged by (``judge``: pass, warn or fail).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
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
        "The sphere stays empty and closed (the object was taken out before this step). The laser is "
        "switched off while the camera takes frames at the scan exposure: they give the black level and "
        "the read noise.",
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


class Verdict(StrEnum):
    """How a step's figures compare with its tolerances: ``fail`` is not kept (the step is run again)."""

    PASS = "pass"
    WARN = "warn"
    FAIL = "fail"


@dataclass(frozen=True)
class Tolerance:
    """One figure of a step (``StepResult.figures[figure]``) and its bounds, in the figure's own units: a
    pass up to ``good``, a warning up to ``usable``, a failure beyond (``at_least``: the bounds are lower
    bounds). ``unit`` is what the operator reads; ``%`` shows a fraction times 100."""

    figure: str
    what: str
    unit: str
    good: float
    usable: float
    at_least: bool = False

    def verdict(self, value: float) -> Verdict:
        if math.isnan(value):  # the figure could not be measured
            return Verdict.FAIL
        sign = -1.0 if self.at_least else 1.0  # compare lower bounds as upper bounds of -value
        if sign * value <= sign * self.good:
            return Verdict.PASS
        return Verdict.WARN if sign * value <= sign * self.usable else Verdict.FAIL

    def shown(self, value: float) -> str:
        """``value`` as the operator reads it: a ``%`` figure is a fraction, shown times 100."""
        return _number(100.0 * value if self.unit == "%" else value)

    def bounds_text(self) -> str:
        sign = ">=" if self.at_least else "<="
        return (
            f"pass {sign} {self.shown(self.good)}, warn {sign} {self.shown(self.usable)} {self.unit}".rstrip()
        )


#: The tolerances of each step. Where they come from: the virtual stage's default camera and the floors
#: the calibration recovers its truth to (issue 6: image centre 0.2 px, laser rays 0.05 deg rms), with
#: margins of 3-10x between pass and usable; measured on the default stage (empty sphere): black level
#: +-0.0005 DN, edge residual 0.053 px, roll spread 0 (one port), spot residuals 0.0032 deg rms, 225/225
#: spots, flat-field residual 1.2 %, albedo +-0.0005.
TOLERANCES: dict[str, tuple[Tolerance, ...]] = {
    "dark": (Tolerance("uncertainty_dn", "black level uncertainty", "DN", 0.05, 0.5),),
    "response": (
        Tolerance("linearity_rms_rel", "linearised sweep, rms per code", "%", 0.02, 0.10),
        Tolerance("codes_seen", "share of the codes 10-245 seen", "%", 0.9, 0.5, at_least=True),
    ),
    "fisheye": (
        Tolerance("edge_residual_px", "image circle edge residual", "px", 0.5, 2.0),
        Tolerance("roll_spread_deg", "roll spread over the ports", "deg", 0.3, 2.0),
    ),
    "laser_frame": (
        Tolerance("rms_deg", "laser spot residual, rms", "deg", 0.05, 0.25),
        Tolerance("coverage", "share of the grid's spots found", "%", 0.95, 0.5, at_least=True),
    ),
    "sphere": (
        Tolerance("flat_residual_rel", "flat field residual", "%", 0.03, 0.10),
        Tolerance("albedo_uncertainty", "albedo uncertainty", "", 0.01, 0.05),
    ),
}


@dataclass(frozen=True)
class Check:
    """One figure against its tolerance."""

    tolerance: Tolerance
    value: float
    verdict: Verdict

    def text(self) -> str:
        t = self.tolerance
        return f"{self.verdict.value}: {t.what} {t.shown(self.value)} {t.unit} ({t.bounds_text()})".replace(
            "  ", " "
        )


@dataclass(frozen=True)
class StepVerdict:
    """A step's verdict: the worst of its checks (``pass`` for a step without tolerances)."""

    verdict: Verdict
    checks: tuple[Check, ...]

    def failures(self) -> str:
        """The failed checks in one sentence ("" when none failed)."""
        return "; ".join(c.text() for c in self.checks if c.verdict is Verdict.FAIL)


def judge(result: StepResult) -> StepVerdict:
    """``result``'s figures against ``TOLERANCES[result.name]``; a missing figure is left out."""
    checks = tuple(
        Check(t, float(result.figures[t.figure]), t.verdict(float(result.figures[t.figure])))
        for t in TOLERANCES.get(result.name, ())
        if t.figure in result.figures
    )
    order = (Verdict.PASS, Verdict.WARN, Verdict.FAIL)
    worst = max((c.verdict for c in checks), key=order.index, default=Verdict.PASS)
    return StepVerdict(worst, checks)


def _number(value: float) -> str:
    return f"{value:.3g}"
