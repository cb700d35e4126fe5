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
3. ``sphere``: the evenly lit sphere at a long exposure (the vignetting) and in an HDR bracket whose short
   frames hold the direct spot unclipped: the albedo (the uniform floor against L_avg) and the radiometric
   scale (the spot's integral per watt).
4. ``laser_frame``: on the empty sphere a grid of galvo commands at a short exposure and low power; each
   laser spot found to a fraction of a pixel becomes a wall direction through the fitted fisheye, and the
   two-mirror model is fitted to them by angular residuals.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dualstage.processing import fisheye
from dualstage.processing.fisheye_fit import CircleFit, fit_image_circle
from dualstage.processing.fisheye_roll_fit import fit_roll
from dualstage.processing.hdr import merge_linear
from dualstage.processing.laser_frame_fit import LaserFrameFit, fit_laser_frame
from dualstage.processing.laser_spot import find_laser_spot
from dualstage.processing.radiometric_fit import black_level, fit_flat_field, flat_field_map
from dualstage.processing.sphere_fit import fit_albedo, fit_direct_scale, spot_neighbourhood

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
    (``image``, the frame the step fitted, black-subtracted, (H, W, 3)), its features ``(row, col,
    label)`` in continuous pixel coordinates, and the fit's residuals per feature (``residuals``, (K,),
    in ``residual_unit``) for a plot."""

    name: str
    values: dict[str, Any]
    figures: dict[str, float]
    lines: tuple[str, ...]
    image: FloatArray | None = None
    features: tuple[tuple[float, float, str], ...] = ()
    residuals: FloatArray | None = None
    residual_unit: str = ""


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
        "dark", "Dark frames",
        "Remove the object and close the sphere. The laser is switched off while the camera takes frames "
        "at the scan exposure: they give the black level and the read noise.",
    ),
    CalibrationStep(
        "fisheye", "Fisheye image circle",
        "Keep the sphere empty and closed. The laser rests on the wall and lights the sphere evenly; the "
        "image circle (centre and radius) is fitted to the lit edge and the roll to the laser port.",
    ),
    CalibrationStep(
        "sphere", "Sphere: flat field, albedo, radiometric scale",
        "Keep the sphere empty and closed. Frames of the evenly lit sphere give the vignetting; a bracket "
        "that holds the laser spot unclipped gives the wall's albedo and the scale of the direct spot. "
        "The laser power may be lowered.",
    ),
    CalibrationStep(
        "laser_frame", "Laser frame",
        "Keep the sphere empty and closed. The galvo visits a grid of commands wider than any scan; each "
        "laser spot on the wall is found to a fraction of a pixel, and the two-mirror model and its pose "
        "are fitted to them.",
    ),
)  # fmt: skip


@dataclass
class CalibrationRun:
    """See the module docstring; ``instrument`` must be connected. ``on_frame`` sees every raw frame
    the steps take (in the thread that runs them): the wizard's live view."""

    instrument: Instrument
    nominal: Calibration
    settings: CalibrationSettings = field(default_factory=CalibrationSettings)
    on_frame: Callable[[NDArray[Any]], None] | None = None
    results: dict[str, StepResult] = field(default_factory=dict)
    circle: CircleFit | None = None
    roll_deg: float | None = None
    laser: LaserFrameFit | None = None

    # --- the steps --------------------------------------------------------------------------------
    def steps(self) -> tuple[CalibrationStep, ...]:
        """The steps this instrument needs, in order."""
        return STEPS

    def run_step(self, name: str) -> StepResult:
        """Run (or run again: redo) the step called ``name``; later steps use its result."""
        names = [step.name for step in self.steps()]
        if name not in names:
            raise ValueError(f"calibration step {name!r}: not one of {', '.join(names)}")
        result: StepResult = getattr(self, name)()
        return result

    # --- helpers ----------------------------------------------------------------------------------
    def _frame(self) -> NDArray[Any]:
        """One raw frame at the camera's present settings (every step's frames come through here)."""
        image = self.instrument.camera.grab().image
        if self.on_frame is not None:
            self.on_frame(image)
        return image

    def _grab(self, exposure: float, frames: int) -> FloatArray:
        self.instrument.camera.set_exposure(exposure)
        stack = [self._frame().astype(np.float64) for _ in range(frames)]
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
        """Laser off: the black level and the read noise of laser-off frames (``black_level``)."""
        self.instrument.laser.set_enabled(False)
        camera = self.instrument.camera
        camera.set_exposure(self.settings.lit_exposure_s)
        frames = np.stack([self._frame() for _ in range(self.settings.dark_frames)])
        level = black_level(frames)
        result = StepResult(
            "dark",
            {"black_level_dn": level.dn, "read_noise_dn": level.noise_dn},
            {"black_level_dn": level.dn, "noise_dn": level.noise_dn, "uncertainty_dn": level.uncertainty_dn},
            (
                f"black level {level.dn:.3f} DN (+-{level.uncertainty_dn:.4f}), "
                f"read noise {level.noise_dn:.3f} DN",
            ),
            image=frames[0].astype(np.float64) - level.dn,
        )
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
            {
                "edge_residual_px": circle.residual_rms_px,
                "edge_points": float(len(circle.points)),
                "roll_spread_deg": roll.residual_deg,
            },
            (
                f"image circle centre ({circle.cx:.2f}, {circle.cy:.2f}) px, radius {circle.radius:.2f} px "
                f"(edge residual {circle.residual_rms_px:.3f} px rms over {len(circle.points)} points)",
                f"roll {roll.roll_deg:.3f} deg from {len(roll.sightings)} port(s)",
            ),
            image=image,
            features=features,
            residuals=np.hypot(circle.points[:, 0] - circle.cy, circle.points[:, 1] - circle.cx)
            - circle.edge_radius,
            residual_unit="edge point's distance from the fitted circle, px",
        )
        self.results["fisheye"] = result
        return result

    # --- 3. the sphere: flat field, albedo, radiometric scale --------------------------------------
    def sphere(self) -> StepResult:
        """The evenly lit empty sphere at two exposures: the vignetting from the long frames (the indirect
        light is uniform), then, from an HDR bracket whose short frames hold the direct spot unclipped,
        the albedo (floor against L_avg) and the radiometric scale (the spot's integral)."""
        laser, camera, galvo = self.instrument.laser, self.instrument.camera, self.instrument.galvo
        calib, ports = self.fisheye_calibration(), self.nominal.ports()
        black = self._black()
        clip = self.nominal.camera.saturation_dn - black
        wall = fisheye.valid_mask(calib) & ~fisheye.port_mask(calib, ports)
        laser.set_enabled(True)
        galvo.move(*self.settings.lit_command)
        galvo.wait_settled()
        shortest = camera.limits.exposure_min
        power = laser.power
        for _ in range(
            8
        ):  # the spot must not clip at the shortest exposure: lower the power until it does not
            probe = self._grab(shortest, 1) - black
            if probe.max() < 0.6 * clip:
                break
            power = laser.set_power(power / 2)
        else:
            raise ValueError(
                "sphere: the laser spot clips at the shortest exposure even at 1/256 of the power"
            )
        spot = find_laser_spot(probe, valid=wall)
        if spot is None:
            raise ValueError("sphere: no laser spot on the wall: check that the sphere is empty and closed")
        t_short = max(shortest, shortest * 0.5 * clip / float(probe.max()))
        floor = float(np.median((self._grab(1e-4, 1) - black)[wall], axis=0).max())
        t_long = min(camera.limits.exposure_max, 1e-4 * 0.45 * clip / max(floor, 1e-9))
        near = spot_neighbourhood(calib, spot.row, spot.col, radius_px=6.0)
        long = np.stack([self._grab(t_long, 1) - black for _ in range(2)])
        flat_fit = fit_flat_field(long, calib, mask=wall & ~near, saturation=clip)
        times = [t_short] * 8 + [math.sqrt(t_short * t_long), t_long]
        bracket = []
        for t in times:
            camera.set_exposure(t)
            bracket.append(self._frame())
        noise = (
            float(self.results["dark"].values["read_noise_dn"])
            if "dark" in self.results
            else (self.nominal.camera.read_noise_dn)
        )
        hdr = merge_linear(
            np.stack(bracket),
            times,
            black_level=black,
            saturation=self.nominal.camera.saturation_dn,
            gain=self.nominal.camera.electrons_per_dn,
            read_noise=noise,
        )
        flat = flat_field_map(calib, flat_fit.radial)
        rings = _ring_residuals(
            long.mean(axis=0), flat[..., None] * flat_fit.level.mean(axis=0), calib, wall & ~near
        )
        albedo = fit_albedo(hdr.radiance, hdr.variance, calib, ports, flat_field=flat, spot_mask=near)
        scale = fit_direct_scale(
            albedo,
            power_w=power,
            reference_power_w=self.nominal.radiometry.reference_power_w,
            gain=camera.gain,
        )
        result = StepResult(
            "sphere",
            {
                "albedo": [float(v) for v in albedo.albedo],
                "flat_field": [float(c) for c in flat_fit.radial],
                "direct_scale": [float(v) for v in scale.direct_scale],
            },
            {
                "albedo_uncertainty": float(np.max(albedo.uncertainty)),
                "flat_residual_rel": flat_fit.residual_rel,
                "laser_power_w": power,
            },
            (
                f"albedo {_join(albedo.albedo, '.4f')} (+-{np.max(albedo.uncertainty):.4f})",
                f"flat field {_join(flat_fit.radial, '.4f')} (residual {flat_fit.residual_rel:.2%})",
                f"radiometric scale {_join(scale.direct_scale, '.4g')} DN/s per unit reflectance",
            ),
            image=np.asarray(hdr.radiance, dtype=np.float64),
            features=((spot.row, spot.col, "spot"),),
            residuals=rings,
            residual_unit="flat field: mean of frame / fit - 1 per ring of image radius, %",
        )
        self.results["sphere"] = result
        return result

    # --- 4. the laser frame -----------------------------------------------------------------------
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
        brightest: FloatArray | None = None  # every spot in one picture
        for x, y in self.spot_commands():
            galvo.move(int(x), int(y))
            galvo.wait_settled()
            frame = self._frame().astype(np.float64) - black
            brightest = frame if brightest is None else np.maximum(brightest, frame)
            spot = find_laser_spot(frame, valid=valid)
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
            "laser_frame",
            fit.scanner.to_dict(),
            {
                "rms_deg": fit.rms_deg,
                "max_deg": fit.max_deg,
                "spots": float(fit.n_used),
                "coverage": len(found_commands) / total,
            },
            (
                f"{fit.n_used} of {total} spots fitted; residuals {fit.rms_deg:.4f} deg rms, "
                f"{fit.max_deg:.4f} deg max",
            ),
            image=brightest,
            features=tuple((r, c, "") for r, c in zip(rows, cols, strict=True)),
            residuals=fit.residuals_deg,
            residual_unit="angle between the seen and the fitted spot, deg",
        )
        self.results["laser_frame"] = result
        return result

    # --- the file ---------------------------------------------------------------------------------
    def calibration(self, *, source: str = "dualstage calibrate") -> Calibration:
        """The nominal calibration with every measured section replaced; validated."""
        data = self.nominal.to_dict()
        data["source"] = source
        if "dark" in self.results:
            data["camera"]["black_level_dn"] = self.results["dark"].values["black_level_dn"]
            data["camera"]["read_noise_dn"] = self.results["dark"].values["read_noise_dn"]
        if "fisheye" in self.results:
            data["fisheye"].update(self.results["fisheye"].values)
        if "sphere" in self.results:
            values = self.results["sphere"].values
            data["sphere"]["albedo"] = values["albedo"]
            data["flat_field"] = {"radial": values["flat_field"]}
            data["radiometry"]["direct_scale"] = values["direct_scale"]
        if "laser_frame" in self.results:
            data["laser_frame"] = self.results["laser_frame"].values
        return calibration_from_dict(data, source=source)


def _join(values: Any, spec: str) -> str:
    return ", ".join(format(float(v), spec) for v in values)


def _ring_residuals(
    image: FloatArray, model: FloatArray, calib: fisheye.FisheyeCalibration, mask: NDArray[np.bool_]
) -> FloatArray:
    """Mean of ``image / model - 1`` (both (H, W, 3)) over ``mask`` in 16 rings of image radius, %, (16,)
    (NaN where a ring holds no pixel)."""
    rows, cols = fisheye.pixel_centres(calib)
    r = np.hypot(cols - calib.cx, rows - calib.cy) / calib.radius
    ring = np.minimum((r * 16).astype(np.int64), 15)
    ratio = (image / np.maximum(model, 1e-12) - 1.0).mean(axis=2)
    sums = np.bincount(ring[mask], weights=ratio[mask], minlength=16)
    counts = np.bincount(ring[mask], minlength=16)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(100.0 * sums / counts, dtype=np.float64)
