"""The calibration's acquisitions: what each step asks of the instrument, and which fit it feeds.

A ``CalibrationRun`` takes frames from a connected instrument and fits, one step at a time, what a
calibration file holds; the headless ``dualstage calibrate`` runs every step, the desktop wizard one per
page (redo = run the step again). ``nominal`` is the rig's design calibration (or the last one): it gives
the geometry that is entered, not measured (ports, the object region, the camera's sensor constants) and
the starting guess of the laser frame. Each step returns a ``StepResult`` with its figures.

Steps (the order matters: each uses what the earlier ones measured; ``STEPS`` holds it):
1. ``dark``: laser off, frames at each exposure of the calibration's own shots: the black level.
2. ``response`` (8-bit cameras only; below).
3. ``fisheye``: the evenly lit empty sphere (the laser on the wall; the bounce light is uniform), several
   frames averaged: the image circle (centre, radius) and the roll from the laser port.
4. ``laser_frame``: on the empty sphere a grid of galvo commands at a short exposure; each laser spot is
   found to a fraction of a pixel, and the two-mirror model and the lens's radial correction (with the
   image radius it implies) are fitted to their pixels together (``fit_laser_frame_and_lens``).
5. ``sphere``: the evenly lit sphere at a long exposure (the vignetting) and in an HDR bracket whose short
   frames hold the direct spot unclipped: the albedo (the uniform floor against L_avg) and the radiometric
   scale (the spot's integral per watt), through the lens as step 4 fitted it.

Each step's frames are a plan (``plans/calibration_frames.py``) run on the engine, which owns the
retries, the cancel (``cancel``: the engine's abort) and the laser: it is off after every step. A device
error that outlasts its retries fails the step (the operator fixes the rig and runs the step again).

Running a step again (redo) forgets the steps after it: they used its result and must run again.

An 8-bit camera (``camera.bit_depth`` as the device reports it) has a non-linear response, and its run
has a ``response`` step right after ``dark`` (``steps()`` leaves it out for linear cameras): an exposure
sweep of the evenly lit empty sphere, from mostly dark to mostly clipped frames, gives the inverse
response (``response_sweep``). From then on every frame a step sees is linearised through it
(``_frame``), in "code-128 units" (``f^-1(128) = 1``) with black 0, clip ``f^-1(255)``, and HDR brackets
are merged with ``merge_nonlinear_hdr``: the radiometric scale is in those units per second, which
processing reproduces by linearising the same way. Until it has run, the nominal calibration's
``camera.response`` (the last one) serves, if it has one. An 8-bit camera's black level is 0 by definition.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from dualstage.processing import fisheye
from dualstage.processing.fisheye_fit import CircleFit, fit_image_circle
from dualstage.processing.fisheye_roll_fit import fit_roll
from dualstage.processing.hdr import HdrMerge, merge_linear
from dualstage.processing.laser_lens_fit import LaserLensFit, fit_laser_frame_and_lens
from dualstage.processing.radiometric_fit import black_level, fit_flat_field, flat_field_map
from dualstage.processing.response import linearize, merge_nonlinear_hdr
from dualstage.processing.sphere_fit import fit_albedo, fit_direct_scale, spot_neighbourhood

from .calibration import Calibration
from .calibration_merge import merged_calibration
from .calibration_steps import STEPS, CalibrationCancelled, CalibrationSettings, CalibrationStep, StepResult
from .engine import messages as m
from .engine.engine import RunAborted, RunEngine
from .engine.plan import Messages, Plan
from .instrument import Instrument
from .plans import calibration_frames as frames_of
from .response_sweep import CHECKED_CODES, exposure_sweep, fit_response, sweep_wall
from .sphere_contents import contents_text

R = TypeVar("R")

FloatArray = NDArray[np.float64]
#: Below this share of the grid's spots seen, the laser frame step says the wall may be hidden (an empty
#: perturbed stage shows all of them; a glossy ball in the sphere hides 12 %).
COVERAGE_WARNING = 0.95
#: The fewest laser spots the laser frame's fit takes: its model has 13 parameters (pose, gains, offsets,
#: separation, nonlinearity and two lens terms), each spot gives 2 equations, and 20 spots leave a
#: residual to judge it by.
MIN_SPOTS = 20


@dataclass
class CalibrationRun:
    """See the module docstring; ``instrument`` must be connected. ``on_frame`` sees every raw frame
    the steps take (in the thread that runs them): the wizard's live view."""

    instrument: Instrument
    nominal: Calibration
    settings: CalibrationSettings = field(default_factory=CalibrationSettings)
    on_frame: Callable[[NDArray[Any]], None] | None = None
    engine: RunEngine = field(init=False, repr=False)
    _cancelled: threading.Event = field(default_factory=threading.Event, repr=False)
    results: dict[str, StepResult] = field(default_factory=dict)
    circle: CircleFit | None = None
    roll_deg: float | None = None
    laser: LaserLensFit | None = None

    def __post_init__(self) -> None:
        self.engine = RunEngine(self.instrument, pause_on_fault=False)

    # --- the steps --------------------------------------------------------------------------------
    def steps(self) -> tuple[CalibrationStep, ...]:
        """The steps this instrument needs, in order (``response`` only for an 8-bit camera)."""
        return tuple(step for step in STEPS if step.name != "response" or self.nonlinear)

    @property
    def nonlinear(self) -> bool:
        """Whether the camera delivers 8-bit codes, linear only through a response (its reported depth)."""
        return self.instrument.camera.bit_depth == 8

    def camera_response(self) -> NDArray[np.float32] | None:
        """The inverse response (256, 3) that linearises the frames: the response step's, else the nominal
        calibration's; None for a linear camera or before any is known."""
        if not self.nonlinear:
            return None
        if "response" in self.results:
            return np.asarray(self.results["response"].values["response"], dtype=np.float32)
        if self.nominal.camera.bit_depth == 8 and self.nominal.camera.response:
            return np.asarray(self.nominal.camera.response, dtype=np.float32)
        return None

    def planned_frames(self, name: str) -> int:
        """About how many frames the step ``name`` takes (for the time left): the counts of its plan; the
        response sweep's from its typical length (its exposures depend on the wall's light)."""
        s = self.settings
        return {
            "dark": s.dark_frames,
            "response": 40,
            "fisheye": s.lit_frames,
            "laser_frame": s.grid**2,
            "sphere": 14,  # a probe or two, the floor, two long frames and a 10-frame bracket
        }[name]

    def run_step(self, name: str) -> StepResult:
        """Run (or run again: redo) the step called ``name``; later steps use its result."""
        names = [step.name for step in self.steps()]
        if name not in names:
            raise ValueError(f"calibration step {name!r}: not one of {', '.join(names)}")
        contents = self.instrument.contents
        if contents is not None and contents.holds_object:
            title = next(step.title for step in self.steps() if step.name == name)
            raise ValueError(
                f"{title}: {contents_text(contents)}: every calibration step needs the sphere empty; take "
                "the object out (the calibration wizard's first page, or Instrument > Take the object out) "
                "and run the step again"
            )
        measure: dict[str, Callable[[], StepResult]] = {
            "dark": self.dark,
            "response": self.response,
            "fisheye": self.fisheye,
            "laser_frame": self.laser_frame,
            "sphere": self.sphere,
        }
        result = measure[name]()
        self._forget_after(name)
        return result

    def _forget_after(self, name: str) -> None:
        """Drop the results of the steps after ``name``: they were measured with what it replaced."""
        names = [step.name for step in self.steps()]
        for later in names[names.index(name) + 1 :]:
            self.results.pop(later, None)
            if later == "laser_frame":
                self.laser = None

    # --- helpers ---------------------------------------------------------------------------------
    def cancel(self) -> None:
        """Stop the calibration (from any thread): the step that runs raises ``CalibrationCancelled`` at
        its next frame, and so does every step asked for after it (a step queued when the wizard closed
        must not start)."""
        self._cancelled.set()
        self.engine.abort()

    def _acquire(self, name: str, messages: Messages[R]) -> R:
        """Run one step's plan on the engine; its result."""

        def unless_cancelled() -> Messages[R]:
            # Checked once the engine runs: a cancel that came before (the engine idle) is not lost.
            if self._cancelled.is_set():
                self.engine.abort()
                yield m.Checkpoint()
            return (yield from messages)

        try:
            return self.engine.run(Plan(f"calibration: {name}", unless_cancelled()))
        except RunAborted:
            raise CalibrationCancelled("calibration: cancelled") from None

    def _linear(self, image: NDArray[Any]) -> NDArray[Any]:
        """One frame in linear values: raw DN for a linear camera; an 8-bit camera's codes through its
        response (code-128 units, black 0)."""
        if not self.nonlinear:
            return image
        response = self.camera_response()
        if response is None:
            raise ValueError(
                "this 8-bit camera's frames are linear only through its response: run the response step "
                "first (or start from a calibration that has camera.response)"
            )
        return linearize(image, response)

    def _taker(self) -> frames_of.FrameTaker:
        return frames_of.FrameTaker(self._linear, self.on_frame)

    def _black(self) -> float:
        if self.nonlinear:
            return 0.0
        dark = self.results.get("dark")
        return float(dark.values["black_level_dn"]) if dark else self.nominal.camera.black_level_dn

    def _clip(self) -> float:
        """Where the values of ``_frame`` less ``_black`` clip: the response at code 255 (its lowest
        channel) for an 8-bit camera, the saturation above black for a linear one."""
        response = self.camera_response()
        if response is not None:
            return float(response[-1].min())
        return self.nominal.camera.saturation_dn - self._black()

    def _unit(self) -> str:
        return "code-128 units" if self.nonlinear else "DN"

    def _merge(self, bracket: NDArray[Any], times: list[float]) -> HdrMerge:
        """HDR merge of raw frames ``(K, H, W, 3)``: ``merge_linear`` with the noise model of a linear
        camera, ``merge_nonlinear_hdr`` through an 8-bit camera's response (its variance: the rounding)."""
        response = self.camera_response()
        if response is not None:
            return merge_nonlinear_hdr(bracket, times, response)
        noise = (
            float(self.results["dark"].values["read_noise_dn"])
            if "dark" in self.results
            else (self.nominal.camera.read_noise_dn)
        )
        return merge_linear(
            bracket,
            times,
            black_level=self._black(),
            saturation=self.nominal.camera.saturation_dn,
            gain=self.nominal.camera.electrons_per_dn,
            read_noise=noise,
        )

    def _camera_port_half_angle(self) -> float:
        for port in self.nominal.ports():
            if np.dot(port.direction, (0.0, 0.0, 1.0)) > math.cos(math.radians(1.0)):
                return float(port.half_angle)
        return 0.0

    def fisheye_calibration(self) -> fisheye.FisheyeCalibration:
        """The fisheye as measured so far: nominal before the fisheye step, with the nominal lens until
        the laser frame step has fitted it."""
        if self.laser is not None:
            return self.laser.fisheye
        if self.circle is None or self.roll_deg is None:
            return self.nominal.fisheye_calibration()
        return self.circle.calibration(roll=math.radians(self.roll_deg), radial=self.nominal.fisheye.radial)

    # --- 1. dark frames ---------------------------------------------------------------------------
    def dark(self) -> StepResult:
        """Laser off: the black level and the read noise of laser-off frames (``black_level``)."""
        frames = self._acquire("dark", frames_of.dark_frames(self.settings, self._taker()))
        if self.nonlinear:
            self.results["dark"] = _dark_codes(frames)
            return self.results["dark"]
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

    # --- 2. 8-bit cameras: the response -----------------------------------------------------------
    def response(self) -> StepResult:
        """8-bit cameras: the inverse response from an exposure sweep of the evenly lit empty sphere."""
        if not self.nonlinear:
            raise ValueError("response: the camera's frames are linear; only 8-bit cameras need a response")
        limits = self.instrument.camera.limits
        wall = sweep_wall(self.fisheye_calibration(), self.nominal.ports())
        requests = exposure_sweep(
            wall,
            start=self.settings.lit_exposure_s,
            exposure_min=limits.exposure_min,
            exposure_max=limits.exposure_max,
            ratio=self.settings.response_ratio,
        )
        sweep = self._acquire("response", frames_of.lit_sweep(self.settings, requests, self._taker()))
        fit = fit_response(sweep, wall, smoothness=self.settings.response_smoothness)
        checked = fit.checked[np.isfinite(fit.checked)]
        rms = float(np.sqrt(np.mean(checked**2))) if checked.size else math.nan
        worst = float(np.max(np.abs(checked))) if checked.size else math.nan
        seen = checked.size / fit.checked.size
        middle = int(np.argmin([abs(np.median(im[wall]) - 128.0) for im in sweep.images]))
        lines = [
            f"{sweep.times.size} exposures from {sweep.times[0]:.3g} to {sweep.times[-1]:.3g} s; "
            f"f^-1 at codes 32, 64, 192, 255: {_join(fit.response[[32, 64, 192, 255]].mean(axis=1), '.4g')} "
            "(1 at code 128)",
            f"linearised sweep: per code {rms:.2%} rms, {worst:.2%} max over codes "
            f"{CHECKED_CODES.start}-{CHECKED_CODES.stop - 1} ({seen:.0%} of them seen); "
            + (f"{fit.raised} codes raised to keep it non-decreasing" if fit.raised else "non-decreasing"),
        ]
        if self.nominal.camera.bit_depth != 8:
            lines.append(
                f"the nominal calibration says bit_depth {self.nominal.camera.bit_depth}; the camera "
                "delivers 8-bit codes, and the file will say 8"
            )
        result = StepResult(
            "response",
            {
                "bit_depth": 8,
                "black_level_dn": 0.0,
                "saturation_dn": 255.0,
                "response": [[float(v) for v in row] for row in fit.response],
            },
            {
                "exposures": float(sweep.times.size),
                "shortest_s": float(sweep.times[0]),
                "longest_s": float(sweep.times[-1]),
                "linearity_rms_rel": rms,
                "linearity_max_rel": worst,
                "codes_seen": seen,
                "codes_raised": float(fit.raised),
            },
            tuple(lines),
            image=np.asarray(linearize(sweep.images[middle], fit.response), dtype=np.float64),
            residuals=100.0 * fit.linearity,
            residual_unit="linearised sweep per code: mean of f^-1(z) / (exposure x merged radiance) - 1, %",
            residual_axis="8-bit code z",
        )
        self.results["response"] = result
        return result

    # --- 3. the fisheye ---------------------------------------------------------------------------
    def fisheye(self) -> StepResult:
        """Image circle and roll from the evenly lit empty sphere."""
        lit = frames_of.lit_frame(self.settings, self._taker())
        image = self._acquire("fisheye", lit) - self._black()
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
            residual_axis="edge point, in order of azimuth",
        )
        self.results["fisheye"] = result
        return result

    # --- 5. the sphere: flat field, albedo, radiometric scale --------------------------------------
    def sphere(self) -> StepResult:
        """The evenly lit empty sphere at two exposures: the vignetting from the long frames (the indirect
        light is uniform), then, from an HDR bracket whose short frames hold the direct spot unclipped,
        the albedo (floor against L_avg) and the radiometric scale (the spot's integral)."""
        camera = self.instrument.camera
        calib, ports = self.fisheye_calibration(), self.nominal.ports()
        wall = fisheye.wall_mask(calib, ports)
        limits = (camera.limits.exposure_min, camera.limits.exposure_max)
        plan = frames_of.sphere_frames(
            self.settings, self._taker(), wall, self._black(), self._clip(), limits
        )
        taken = self._acquire("sphere", plan)
        spot, long, power = taken.spot, taken.long, taken.power_w
        near = spot_neighbourhood(calib, spot.row, spot.col, radius_px=6.0)
        flat_fit = fit_flat_field(long, calib, mask=wall & ~near, saturation=self._clip())
        hdr = self._merge(taken.bracket, taken.times)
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
                f"vignetting (flat-field) coefficient {_join(flat_fit.radial, '.4f')}, residual "
                f"{flat_fit.residual_rel:.2%} rms over the wall",
                f"radiometric scale {_join(scale.direct_scale, '.4g')} {self._unit()}/s per unit reflectance",
            ),
            image=np.asarray(hdr.radiance, dtype=np.float64),
            features=((spot.row, spot.col, "spot"),),
            residuals=rings,
            residual_unit="flat field: mean of frame / fit - 1 in each ring of image radius, % (signed; "
            "the residual above is the rms over every wall pixel)",
            residual_axis="ring of image radius, centre (0) to rim (15)",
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
        """Spots on the empty sphere's wall over a grid of commands, fitted by the two-mirror model and
        the lens's radial correction together."""
        if self.circle is None or self.roll_deg is None:
            raise ValueError("laser frame: run the fisheye step first (the spots are fitted in its circle)")
        self.laser = None  # a redo starts from the nominal lens
        calib = self.fisheye_calibration()
        valid = fisheye.valid_mask(calib) & ~fisheye.port_mask(calib, self.nominal.ports())
        s = self.settings
        grid = self._acquire(
            "laser frame",
            frames_of.spot_grid(
                self.spot_commands(), s.spot_exposure_s, s.spot_power_w, self._taker(), valid, self._black()
            ),
        )
        found_commands, rows, cols, brightest = grid.commands, grid.rows, grid.cols, grid.brightest
        total = len(self.spot_commands())
        if len(found_commands) < MIN_SPOTS:
            raise ValueError(
                f"laser frame: {len(found_commands)} of the grid's {total} laser spots found on the wall, "
                f"at least {MIN_SPOTS} needed: check that the sphere is empty and closed, that the laser "
                "is on (interlock closed), and the spot exposure and laser power (a spot must stand out "
                "of the bounce light without clipping)"
            )
        joint = fit_laser_frame_and_lens(
            np.asarray(found_commands, dtype=np.float64),
            rows,
            cols,
            self.circle,
            roll=math.radians(self.roll_deg),
            initial=self.nominal.scanner(),
            radial=self.nominal.fisheye.radial,
            terms=self.settings.radial_terms,
            camera_port_half_angle=self._camera_port_half_angle(),
        )
        self.laser = joint
        fit, lens = joint.laser, joint.fisheye
        result = StepResult(
            "laser_frame",
            {
                "laser_frame": fit.scanner.to_dict(),
                "fisheye": {"radius": lens.radius, "radial": list(lens.radial)},
            },
            {
                "rms_deg": fit.rms_deg,
                "max_deg": fit.max_deg,
                "rms_px": joint.residual_rms_px,
                "nominal_lens_rms_deg": joint.nominal_rms_deg,
                "spots": float(fit.n_used),
                "coverage": len(found_commands) / total,
            },
            (
                f"{fit.n_used} of {total} spots fitted; residuals {fit.rms_deg:.4f} deg rms, "
                f"{fit.max_deg:.4f} deg max ({joint.residual_rms_px:.4f} px rms)",
                f"lens radial correction {_join(lens.radial, '.5f')} "
                f"(+-{_join(joint.radial_uncertainty, '.5f')}), image radius {lens.radius:.2f} px; "
                f"with the nominal lens the residuals were {joint.nominal_rms_deg:.4f} deg rms",
                *(
                    ()
                    if len(found_commands) == total
                    else (
                        f"{total - len(found_commands)} of {total} spots not seen (blocked or off the wall), "
                        f"{len(found_commands) - fit.n_used} found but left out of the fit"
                        + (
                            ""
                            if len(found_commands) >= COVERAGE_WARNING * total
                            else ": if something in the sphere hides part of the wall, remove it and run "
                            "this step again"
                        ),
                    )
                ),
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
        return merged_calibration(self.nominal, self.results, source=source)


def _join(values: Any, spec: str) -> str:
    return ", ".join(format(float(v), spec) for v in values)


def _dark_codes(frames: NDArray[Any]) -> StepResult:
    """An 8-bit camera's dark frames (D, H, W, 3): its black level is 0 by definition (the response starts
    at code 0, and what read noise leaves above it is in the response's lowest codes); they show stray
    light."""
    mean = float(frames.mean())
    above = float(np.mean(frames > 0))
    return StepResult(
        "dark",
        {"black_level_dn": 0.0},
        {"black_level_dn": 0.0, "mean_code": mean, "above_zero": above},
        (
            f"8-bit camera: black level 0 by definition; the dark frames read code {mean:.2f} on average, "
            f"{above:.1%} of samples above 0",
        ),
        image=frames[0].astype(np.float64),
    )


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
