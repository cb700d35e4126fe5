"""Fisheye calibration fits against analytic images and the virtual stage's truth, with perturbed lenses.

Tolerances are the calibration's requirements and are not widened: image-circle centre within 0.2 px,
radius within 0.1 %, roll within 0.1 degrees. The stage point-samples each pixel at its centre (ports and
the rim are hard-edged), so the laser port's ~60-pixel blob limits the roll to about 0.04 degrees rms
(0.08 at worst over 40 random lenses); the circle's ~1400 edge points give about 0.01 px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from dualstage.plugins.virtual_stage.config import StageConfig, stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage
from dualstage.plugins.virtual_stage.true_calibration import calibration_for
from dualstage.plugins.virtual_stage.truth import StageTruth
from dualstage.processing import fisheye
from dualstage.processing.errors import InputError
from dualstage.processing.fisheye import FisheyeCalibration, Port
from dualstage.processing.fisheye_fit import fit_image_circle, port_edge_scale
from dualstage.processing.fisheye_lens_fit import check_equisolid, fit_radial
from dualstage.processing.fisheye_roll_fit import fit_roll

CENTRE_PX = 0.2
RADIUS_REL = 1e-3
ROLL_DEG = 0.1
SEEDS = (0, 1, 2)


@dataclass(frozen=True)
class Shot:
    """An averaged lit frame of a perturbed stage, its truth, and laser spots at known directions."""

    config: StageConfig
    truth: FisheyeCalibration
    ports: tuple[Port, ...]
    image: np.ndarray  # (H, W, 3) black-subtracted mean of the lit frames
    spots: np.ndarray  # (K, 2) measured (row, col)
    directions: np.ndarray  # (K, 3) where the true rays meet the wall

    @property
    def camera_port(self) -> Port:
        return next(p for p in self.ports if p.name == "camera")


def _perturbed_camera(seed: int) -> dict[str, object]:
    rng = np.random.default_rng(seed)
    return {
        "cx": 193.6 + rng.uniform(-3, 3),
        "cy": 190.8 + rng.uniform(-3, 3),
        "radius": rng.uniform(182, 188),
        "roll_deg": rng.uniform(-8, 8),
        "radial": [rng.uniform(-0.03, 0.03), rng.uniform(-0.02, 0.02)],
    }


def _spot_centroid(frame: np.ndarray) -> tuple[float, float] | None:
    """Floor-subtracted centroid of the brightest 7 x 7 window, or None if there is no spot there."""
    gray = frame.sum(axis=2)
    i, j = np.unravel_index(np.argmax(gray), gray.shape)
    win = gray[i - 3 : i + 4, j - 3 : j + 4]
    if win.shape != (7, 7):
        return None
    border = np.concatenate([win[0], win[-1], win[1:-1, 0], win[1:-1, -1]])
    w = win - np.median(border)
    if w.sum() < 1000:  # absorbed by a port
        return None
    rows, cols = np.mgrid[i - 3 : i + 4, j - 3 : j + 4] + 0.5
    return float((w * rows).sum() / w.sum()), float((w * cols).sum() / w.sum())


def _far_wall(origin: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Where a ray from outside the unit sphere, through it, meets the wall on the far side."""
    b = origin @ direction
    return origin + (-b + math.sqrt(b * b - (origin @ origin - 1.0))) * direction


@pytest.fixture(scope="module", params=SEEDS, ids=lambda s: f"seed{s}")
def shot(request: pytest.FixtureRequest) -> Shot:
    config = stage_config(
        {
            "scene": "empty",
            "seed": request.param,
            "camera": _perturbed_camera(request.param),
            "galvo": {"jitter_units": 0.0},
        }  # the spots' truth is evaluated at the commands
    )
    instrument = build_virtual_stage(config)
    instrument.connect()
    try:
        cal = calibration_for(instrument)
        ports = tuple(
            Port(p["name"], tuple(p["direction"]), math.radians(p["half_angle_deg"]))
            for p in cal["sphere"]["ports"]
        )
        black = cal["camera"]["black_level_dn"]
        # The evenly lit sphere: the spot of the resting galvo lands opposite the laser port, far from the
        # rim and the port; four 20 ms frames (~2700 DN of floor, below clipping) for low noise.
        instrument.laser.set_enabled(True)
        instrument.camera.set_exposure(0.02)
        image = np.mean([instrument.camera.grab().image for _ in range(4)], axis=0) - black
        # Spots: low power and 10 us, so the floor is negligible and the spot is not clipped.
        instrument.laser.set_power(1e-4)
        instrument.camera.set_exposure(1e-5)
        truth = StageTruth(config)
        spots, directions = [], []
        for x in np.linspace(-28000, 28000, 5).astype(int):
            for y in np.linspace(-28000, 28000, 5).astype(int):
                instrument.galvo.move(int(x), int(y))
                instrument.galvo.wait_settled()
                found = _spot_centroid(instrument.camera.grab().image.astype(float) - black)
                if found is not None:
                    origin, direction = truth.rays(float(x), float(y))
                    spots.append(found)
                    directions.append(_far_wall(origin, direction))
    finally:
        instrument.close()
    return Shot(config, truth.calibration, ports, image, np.array(spots), np.array(directions))


def test_image_circle_matches_the_stage_truth(shot: Shot) -> None:
    t = shot.truth
    fit = fit_image_circle(shot.image, camera_port_half_angle=shot.camera_port.half_angle, radial=t.radial)
    errors = (fit.cx - t.cx, fit.cy - t.cy, fit.radius / t.radius - 1)
    assert abs(errors[0]) < CENTRE_PX and abs(errors[1]) < CENTRE_PX, errors
    assert abs(errors[2]) < RADIUS_REL, errors
    # The lit edge is the camera port's edge, inside the rim by the port's share of the radius.
    assert fit.edge_radius == pytest.approx(
        t.radius * port_edge_scale(shot.camera_port.half_angle, t.radial), abs=0.2
    )
    assert fit.residual_rms_px < 0.35  # point-sampled rim: uniform +-0.5 px is 0.29 px rms
    assert fit.points.shape[1] == 2 and fit.points.shape[0] > 1000


def test_roll_matches_the_stage_truth(shot: Shot) -> None:
    t = shot.truth
    circle = fit_image_circle(shot.image, camera_port_half_angle=shot.camera_port.half_angle, radial=t.radial)
    fit = fit_roll(shot.image, circle, ports=shot.ports, radial=t.radial)
    assert abs(fit.roll_deg - math.degrees(t.roll)) < ROLL_DEG, fit
    # Only the laser port is off the axis; its blob has the model's size and sits at the model's radius.
    (laser,) = fit.sightings
    assert laser.name == "laser"
    assert laser.pixels == pytest.approx(laser.expected_pixels, rel=0.15)
    assert abs(laser.radial_offset_px) < 0.3
    assert fit.residual_deg == 0.0
    assert fit.roll == pytest.approx(math.radians(fit.roll_deg))


def test_circle_roll_and_lens_fitted_together(shot: Shot) -> None:
    """No truth in: circle for an ideal lens, roll, then the lens from spots with the radius re-derived."""
    t, alpha = shot.truth, shot.camera_port.half_angle
    circle = fit_image_circle(shot.image, camera_port_half_angle=alpha)
    roll = fit_roll(shot.image, circle, ports=shot.ports)
    lens = fit_radial(
        shot.spots[:, 0],
        shot.spots[:, 1],
        shot.directions,
        circle,
        roll=roll.roll,
        camera_port_half_angle=alpha,
    )
    assert abs(lens.radius / t.radius - 1) < RADIUS_REL, lens
    assert abs(circle.cx - t.cx) < CENTRE_PX and abs(circle.cy - t.cy) < CENTRE_PX
    assert abs(roll.roll_deg - math.degrees(t.roll)) < ROLL_DEG  # the roll does not need the radius
    # The spots fit the model to their centroid noise plus the roll's error along the azimuth.
    lever = np.hypot(shot.spots[:, 1] - t.cx, shot.spots[:, 0] - t.cy).max()
    assert lens.residual_max_px < 0.05 + math.radians(ROLL_DEG) * lever
    # The fitted lens curve g(s) R is the true one to half the centre tolerance, over the whole circle.
    s = np.linspace(0.0, 1.0, 201)
    curve = fisheye._radial_forward(s, lens.radial) * lens.radius
    assert np.abs(curve - fisheye._radial_forward(s, t.radial) * t.radius).max() < CENTRE_PX / 2
    assert check_equisolid(circle.calibration(radial=lens.radial)).max_px == pytest.approx(
        check_equisolid(t).max_px, abs=CENTRE_PX / 2
    )
    refit = fit_image_circle(shot.image, camera_port_half_angle=alpha, radial=lens.radial)
    assert refit.radius == pytest.approx(lens.radius, rel=1e-8)


def _disc(calib: FisheyeCalibration, edge: float, ports: tuple[Port, ...] = ()) -> np.ndarray:
    """A point-sampled lit disc of radius ``edge`` px, 25 % vignetting, ports black, as the stage renders."""
    rows, cols = fisheye.pixel_centres(calib)
    r = np.hypot(cols - calib.cx, rows - calib.cy) / calib.radius
    image = np.where(r * calib.radius < edge, 1000.0 * (1 - 0.25 * r * r), 0.0)
    if ports:
        image[fisheye.port_mask(calib, ports)] = 0.0
    return image


@pytest.mark.parametrize(
    ("cx", "cy", "radius"), [(100.0, 100.0, 90.0), (101.37, 98.62, 95.3), (96.2, 103.9, 99.0)]
)
def test_circle_of_a_point_sampled_disc_also_cut_by_the_frame(cx: float, cy: float, radius: float) -> None:
    calib = FisheyeCalibration(width=200, height=200, cx=cx, cy=cy, radius=radius)
    alpha = math.radians(4.0)
    fit = fit_image_circle(_disc(calib, radius * port_edge_scale(alpha)), camera_port_half_angle=alpha)
    assert abs(fit.cx - cx) < CENTRE_PX and abs(fit.cy - cy) < CENTRE_PX
    assert abs(fit.radius / radius - 1) < RADIUS_REL
    if cx - fit.edge_radius < 0:  # the lit edge leaves the frame: those rays are dropped, the rest suffice
        assert fit.rejected > 0


def test_port_edge_scale_is_the_equisolid_radius_of_the_port_edge() -> None:
    assert port_edge_scale(0.0) == 1.0
    alpha = math.radians(4.0)
    s = math.sqrt(2) * math.sin(math.pi / 4 - alpha / 4)  # the wall 4 deg from the zenith: phi = 88 deg
    assert port_edge_scale(alpha) == pytest.approx(s)
    assert port_edge_scale(alpha, (0.02,)) == pytest.approx(s + 0.02 * s * (1 - s * s))


def test_roll_from_two_ports_agrees_and_reports_their_spread() -> None:
    calib = FisheyeCalibration(
        width=384, height=384, cx=191.3, cy=193.8, radius=185.0, roll=math.radians(-5.3)
    )  # the stage's scale: the laser port's blob has ~60 pixels
    ports = (
        Port("camera", (0.0, 0.0, 1.0), math.radians(4.0)),
        Port("laser", (math.cos(0.26), 0.0, math.sin(0.26)), math.radians(3.0)),
        Port("spare", (-0.5, 0.6, -0.3), math.radians(4.0)),
    )
    image = _disc(calib, calib.radius * port_edge_scale(ports[0].half_angle), ports)
    circle = fit_image_circle(image, camera_port_half_angle=ports[0].half_angle)
    fit = fit_roll(image, circle, ports=ports)
    assert [s.name for s in fit.sightings] == ["laser", "spare"]
    assert abs(fit.roll_deg + 5.3) < ROLL_DEG
    rolls = np.array([s.roll_deg for s in fit.sightings])
    lever2 = np.array([(s.col - circle.cx) ** 2 + (s.row - circle.cy) ** 2 for s in fit.sightings])
    assert fit.roll_deg == pytest.approx(np.average(rolls, weights=lever2), abs=1e-6)
    assert fit.residual_deg == pytest.approx(np.sqrt(np.mean((rolls - fit.roll_deg) ** 2)), abs=1e-6)


def test_radial_fit_recovers_exact_features() -> None:
    truth = FisheyeCalibration(
        width=384, height=384, cx=190.2, cy=194.7, radius=185.0, roll=0.1, radial=(0.03, -0.02)
    )
    rng = np.random.default_rng(5)
    dirs = rng.normal(size=(40, 3))
    dirs[:, 2] = -np.abs(dirs[:, 2])  # the lower half: s up to the equator's 0.54 and beyond
    rows, cols = fisheye.direction_to_pixel(truth, dirs)
    circle = fit_image_circle(_disc(truth, truth.radius))
    exact = type(circle)(**{**circle.__dict__, "cx": truth.cx, "cy": truth.cy, "radius": truth.radius})
    fit = fit_radial(rows, cols, dirs, exact, roll=truth.roll)
    np.testing.assert_allclose(fit.radial, truth.radial, atol=1e-9)
    assert fit.residual_max_px < 1e-6 and fit.residual_max_deg < 1e-6


def test_equisolid_check_of_one_term_is_analytic() -> None:
    c, radius = 0.03, 180.0
    check = check_equisolid(FisheyeCalibration(width=10, height=10, cx=5, cy=5, radius=radius, radial=(c,)))
    # g(s) - s = c s (1 - s^2) peaks at s = 1/sqrt(3) with 2 c / (3 sqrt(3)).
    assert check.max_px == pytest.approx(2 * c / (3 * math.sqrt(3)) * radius, rel=1e-5)
    assert check.at_radius == pytest.approx(1 / math.sqrt(3), abs=1e-3)
    assert check.max_wall_deg == pytest.approx(2 * check.max_ray_deg)
    ideal = check_equisolid(FisheyeCalibration.centred(10))
    assert ideal.max_px == 0.0 and ideal.max_ray_deg == 0.0


def test_bad_inputs_say_what_is_wrong() -> None:
    with pytest.raises(InputError, match="shape"):
        fit_image_circle(np.ones((10, 10, 4)))
    with pytest.raises(InputError, match="no lit disc"):
        fit_image_circle(np.zeros((64, 64)))
    calib = FisheyeCalibration.centred(128, margin=4.0)
    image = _disc(calib, calib.radius)
    circle = fit_image_circle(image)
    with pytest.raises(InputError, match="off the optical axis"):
        fit_roll(image, circle, ports=[Port("stand", (0.0, 0.0, -1.0), 0.1)])
    with pytest.raises(InputError, match="dark blob"):  # the port is not in this image
        fit_roll(image, circle, ports=[Port("laser", (1.0, 0.0, 0.2), 0.05)])
    with pytest.raises(InputError, match="features"):
        fit_radial([1.0, 2.0], [1.0, 2.0], [[1.0, 0, 0], [0, 1.0, 0]], circle, roll=0.0)
