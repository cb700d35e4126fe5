"""The calibration's acquisitions: what each step asks of the instrument, and which fit it feeds.

A ``CalibrationRun`` takes frames from a connected instrument and fits, one step at a time, what a
calibration file holds; the headless ``dualstage calibrate`` runs every step, the desktop wizard one per
page (redo = run the step again). ``nominal`` is the rig's design calibration (or the last one): it gives
the geometry that is entered, not measured (ports, the object region, the camera's sensor constants) and
the starting guess of the laser frame. Each step returns a ``StepResult`` with its figures.

Steps (the order matters: each uses what the earlier ones measured):
1. ``dark``: laser off, frames at each exposure of the calibration's own shots: the black level.
2. ``fisheye``: the evenly lit empty sphere (the laser on the wall; the bounce light is uniform), several
   frames averaged: the image circle (centre, radius) and the roll from the laser port.
3. ``laser_frame``: on the empty sphere a grid of galvo commands at a short exposure and low power; each
   laser spot found to a fraction of a pixel becomes a wall direction through the fitted fisheye, and the
   two-mirror model is fitted to them by angular residuals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dualstage.processing import fisheye
from dualstage.processing.fisheye_fit import CircleFit, fit_image_circle
from dualstage.processing.fisheye_roll_fit import fit_roll
from dualstage.processing.laser_frame_fit import LaserFrameFit, fit_laser_frame
from dualstage.processing.laser_spot import find_laser_spot

from .calibration import Calibration, calibration_from_dict
from .instrument_bundle import Instrument

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class CalibrationSettings:
    """How the steps take their frames (seconds, watts, command units)."""

    dark_frames: int = 4
    lit_exposure_s: float = 0.02
    lit_frames: int = 4
    lit_command: tuple[int, int] = (0, 0)  # the resting beam: its spot is far from the laser port
    spot_exposure_s: float = 3e-7
    spot_power_w: float | None = None  # None: the laser's present power
    grid: int = 15
    grid_extent: int = 28000  # wider than the scan region: the fit's gains need the wall's curvature


@dataclass(frozen=True)
class StepResult:
    """What a step measured: ``values`` (for the file), ``figures`` (residuals, counts), a picture
    (``image``, the frame the step fitted, black-subtracted) and its features ``(row, col, label)``."""

    name: str
    values: dict[str, Any]
    figures: dict[str, float]
    lines: tuple[str, ...]
    image: FloatArray | None = None
    features: tuple[tuple[float, float, str], ...] = ()


@dataclass
class CalibrationRun:
    """See the module docstring; ``instrument`` must be connected."""

    instrument: Instrument
    nominal: Calibration
    settings: CalibrationSettings = field(default_factory=CalibrationSettings)
    results: dict[str, StepResult] = field(default_factory=dict)
    circle: CircleFit | None = None
    roll_deg: float | None = None
    laser: LaserFrameFit | None = None

    # --- helpers ----------------------------------------------------------------------------------
    def _grab(self, exposure: float, frames: int) -> FloatArray:
        camera = self.instrument.camera
        camera.set_exposure(exposure)
        stack = [camera.grab().image.astype(np.float64) for _ in range(frames)]
        return np.asarray(np.mean(stack, axis=0), dtype=np.float64)

    def _black(self) -> float:
        dark = self.results.get("dark")
        return float(dark.values["black_level_dn"]) if dark else self.nominal.camera.black_level_dn

    def _camera_port_half_angle(self) -> float:
        for port in self.nominal.ports():
            if np.dot(port.direction, (0.0, 0.0, 1.0)) > math.cos(math.radians(1.0)):
                return float(port.half_angle)
        return 0.0

    def fisheye_calibration(self) -> fisheye.FisheyeCalibration:
        """The fisheye as measured so far (the nominal one before the fisheye step)."""
        if self.circle is None or self.roll_deg is None:
            return self.nominal.fisheye_calibration()
        return self.circle.calibration(roll=math.radians(self.roll_deg), radial=self.nominal.fisheye.radial)

    # --- 1. dark frames ---------------------------------------------------------------------------
    def dark(self) -> StepResult:
        """Laser off: the black level (median DN) and the read noise of laser-off frames."""
        self.instrument.laser.set_enabled(False)
        camera = self.instrument.camera
        camera.set_exposure(self.settings.lit_exposure_s)
        frames = np.stack([camera.grab().image.astype(np.float64) for _ in range(self.settings.dark_frames)])
        black = float(np.median(frames))
        noise = float(np.median(np.std(frames, axis=0))) if len(frames) > 1 else 0.0
        result = StepResult(
            "dark", {"black_level_dn": black}, {"black_level_dn": black, "noise_dn": noise},
            (f"black level {black:.2f} DN, frame-to-frame noise {noise:.2f} DN",),
            image=frames[0] - black,
        )  # fmt: skip
        self.results["dark"] = result
        return result

    # --- 2. the fisheye ---------------------------------------------------------------------------
    def fisheye(self) -> StepResult:
        """Image circle and roll from the evenly lit empty sphere."""
        laser = self.instrument.laser
        laser.set_enabled(True)
        galvo = self.instrument.galvo
        galvo.move(*self.settings.lit_command)
        galvo.wait_settled()
        image = self._grab(self.settings.lit_exposure_s, self.settings.lit_frames) - self._black()
        circle = fit_image_circle(
            image, camera_port_half_angle=self._camera_port_half_angle(), radial=self.nominal.fisheye.radial
        )
        roll = fit_roll(image, circle, ports=self.nominal.ports(), radial=self.nominal.fisheye.radial)
        self.circle, self.roll_deg = circle, roll.roll_deg
        features = tuple((s.row, s.col, s.name) for s in roll.sightings)
        result = StepResult(
            "fisheye",
            {"cx": circle.cx, "cy": circle.cy, "radius": circle.radius, "roll_deg": roll.roll_deg},
            {"edge_residual_px": circle.residual_rms_px, "edge_points": float(len(circle.points)),
             "roll_spread_deg": roll.residual_deg},
            (f"image circle centre ({circle.cx:.2f}, {circle.cy:.2f}) px, radius {circle.radius:.2f} px "
             f"(edge residual {circle.residual_rms_px:.3f} px rms over {len(circle.points)} points)",
             f"roll {roll.roll_deg:.3f} deg from {len(roll.sightings)} port(s)"),
            image=image, features=features,
        )  # fmt: skip
        self.results["fisheye"] = result
        return result

    # --- 3. the laser frame -----------------------------------------------------------------------
    def spot_commands(self) -> NDArray[np.int64]:
        """The grid of galvo commands the laser-frame step visits, shape (N, 2)."""
        s = self.settings
        axis = np.rint(np.linspace(-s.grid_extent, s.grid_extent, s.grid)).astype(np.int64)
        x, y = np.meshgrid(axis, axis)
        return np.stack([x.ravel(), y.ravel()], axis=1)

    def laser_frame(self) -> StepResult:
        """Spots on the empty sphere's wall over a grid of commands, fitted by the two-mirror model."""
        laser, galvo, camera = self.instrument.laser, self.instrument.galvo, self.instrument.camera
        if self.settings.spot_power_w is not None:
            laser.set_power(self.settings.spot_power_w)
        laser.set_enabled(True)
        camera.set_exposure(self.settings.spot_exposure_s)
        calib = self.fisheye_calibration()
        valid = fisheye.valid_mask(calib) & ~fisheye.port_mask(calib, self.nominal.ports())
        black = self._black()
        found_commands, rows, cols = [], [], []
        for x, y in self.spot_commands():
            galvo.move(int(x), int(y))
            galvo.wait_settled()
            spot = find_laser_spot(camera.grab().image.astype(np.float64) - black, valid=valid)
            if spot is not None:
                found_commands.append((x, y))
                rows.append(spot.row)
                cols.append(spot.col)
        if len(found_commands) < 20:
            raise ValueError(
                f"laser frame: only {len(found_commands)} laser spots found on the wall (at least 20 needed):"
                " check that the sphere is empty and closed, and the exposure and laser power"
            )
        commands = np.asarray(found_commands, dtype=np.float64)
        wall = fisheye.pixel_to_direction(calib, np.asarray(rows), np.asarray(cols))
        fit = fit_laser_frame(commands, wall, initial=self.nominal.scanner())
        self.laser = fit
        total = len(self.spot_commands())
        result = StepResult(
            "laser_frame", fit.scanner.to_dict(),
            {"rms_deg": fit.rms_deg, "max_deg": fit.max_deg, "spots": float(fit.n_used),
             "coverage": len(found_commands) / total},
            (f"{fit.n_used} of {total} spots fitted; residuals {fit.rms_deg:.4f} deg rms, "
             f"{fit.max_deg:.4f} deg max",),
            features=tuple((r, c, "") for r, c in zip(rows, cols, strict=True)),
        )  # fmt: skip
        self.results["laser_frame"] = result
        return result

    # --- the file ---------------------------------------------------------------------------------
    def calibration(self, *, source: str = "dualstage calibrate") -> Calibration:
        """The nominal calibration with every measured section replaced; validated."""
        data = self.nominal.to_dict()
        data["source"] = source
        if "dark" in self.results:
            data["camera"]["black_level_dn"] = self.results["dark"].values["black_level_dn"]
        if "fisheye" in self.results:
            data["fisheye"].update(self.results["fisheye"].values)
        if "laser_frame" in self.results:
            data["laser_frame"] = self.results["laser_frame"].values
        return calibration_from_dict(data, source=source)
