"""The laser-frame fit against known scanners: synthetic spots from perturbed truths, and the virtual stage.

Spot noise: the virtual stage's centroids lie 0.0025 degrees (per axis, rms) from the true wall points
(tests/processing/test_laser_spot.py); the synthetic spots here get 3x that, 0.0075 degrees per axis.
Acceptance (the calibration's contract): ray directions within 0.05 degrees rms and 0.1 max over the scan
region, +-12000 commands. The fit grid is wider, +-28000 (inside the stage's +-30000 soft limits): the
laser_frame_fit docstring explains why the rays need it.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.galvo_model import scanner_from_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage
from dualstage.plugins.virtual_stage.true_calibration import calibration_for
from dualstage.processing import fisheye
from dualstage.processing.errors import InputError
from dualstage.processing.fisheye import FisheyeCalibration, Port
from dualstage.processing.laser_frame import TwoMirrorScanner
from dualstage.processing.laser_frame_fit import (
    fit_laser_frame,
    predicted_wall_points,
    ray_errors_deg,
    ray_uncertainty_deg,
    rotation_from_vector,
)
from dualstage.processing.laser_spot import find_laser_spot

SPOT_SIGMA_DEG = 0.0075  # per axis: 3x the virtual stage's measured centroid error
ACCEPT_RMS_DEG, ACCEPT_MAX_DEG = 0.05, 0.1
DEFAULTS = stage_config({})
NOMINAL = scanner_from_config(DEFAULTS.galvo, DEFAULTS.sphere)


def grid(limit, n):
    g = np.linspace(-limit, limit, n)
    return np.array([(x, y) for y in g for x in g])


SCAN = grid(12000, 25)
FIT_GRID = grid(28000, 15)


def perturbed(seed, *, extreme=False):
    """A true scanner: the stage's galvo keys changed (mounting tolerances, or across the config's
    ranges), and the mount shifted sideways (which the stage's config cannot do)."""
    rng = np.random.default_rng(seed)
    u = rng.uniform
    if extreme:
        keys = {
            "yaw_deg": u(-20, 20),
            "pitch_deg": u(-20, 20),
            "roll_deg": u(-180, 180),
            "standoff": u(0.01, 0.3),
            "mirror_separation_m": u(0.003, 0.03),
            "gain_x_deg": u(6, 24),
            "gain_y_deg": u(6, 24),
            "offset_x_deg": u(-10, 10),
            "offset_y_deg": u(-10, 10),
            "nonlinearity_x": u(-0.2, 0.2),
            "nonlinearity_y": u(-0.2, 0.2),
        }
        shift = 0.02
    else:
        keys = {
            "yaw_deg": u(-3, 3),
            "pitch_deg": u(-3, 3),
            "roll_deg": u(-5, 5),
            "standoff": u(0.02, 0.08),
            "mirror_separation_m": 0.012 * u(0.7, 1.3),
            "gain_x_deg": 12 * u(0.9, 1.1),
            "gain_y_deg": 12 * u(0.9, 1.1),
            "offset_x_deg": u(-2, 2),
            "offset_y_deg": u(-2, 2),
            "nonlinearity_x": u(-0.05, 0.05),
            "nonlinearity_y": u(-0.05, 0.05),
        }
        shift = 0.01
    config = stage_config({"galvo": keys})
    s = scanner_from_config(config.galvo, config.sphere)
    return TwoMirrorScanner(
        position=s.position + rng.normal(0.0, shift, 3),
        rotation=s.rotation,
        separation=s.separation,
        gain=s.gain,
        offset=s.offset,
        nonlinearity=s.nonlinearity,
    ), rng


def with_noise(points, sigma_deg, rng):
    """Unit vectors turned by isotropic Gaussian angles of ``sigma_deg`` per axis."""
    e = rng.normal(0.0, math.radians(sigma_deg), points.shape)
    e -= np.einsum("ij,ij->i", e, points)[:, None] * points
    q = points + e
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def expected_rms(sigma_deg, n, parameters):
    """Rms residual angle of a least-squares fit: 2n components, ``parameters`` of them absorbed."""
    return sigma_deg * math.sqrt((2 * n - parameters) / n)


def check_rays(fit, truth):
    err = ray_errors_deg(fit.scanner, truth, SCAN)
    rms = float(np.sqrt(np.mean(err.direction_deg**2)))
    assert rms < ACCEPT_RMS_DEG
    assert err.direction_deg.max() < ACCEPT_MAX_DEG
    # And the fit knows how good it is: the error is a few of its own predicted sigmas at most.
    predicted = float(np.sqrt(np.mean(ray_uncertainty_deg(fit, SCAN) ** 2)))
    assert rms < 3.5 * predicted
    return rms, predicted


@pytest.mark.parametrize(
    ("seed", "extreme"), [(0, False), (1, False), (2, False), (3, False), (4, True), (5, True)]
)
def test_recovers_the_rays_of_a_perturbed_scanner(seed, extreme):
    truth, rng = perturbed(seed, extreme=extreme)
    measured = with_noise(predicted_wall_points(truth, FIT_GRID), SPOT_SIGMA_DEG, rng)
    fit = fit_laser_frame(FIT_GRID, measured, initial=NOMINAL)
    n = FIT_GRID.shape[0]
    assert fit.n_used >= n - 1  # 5 sigma: a real point is dropped with probability 4e-6
    # The residual rms estimates its expectation to 1/sqrt(2 (2n - p)) = 3.4 %: 15 % is 4 sigma.
    assert fit.rms_deg == pytest.approx(expected_rms(SPOT_SIGMA_DEG, n, 12), rel=0.15)
    assert fit.max_deg < 5 * SPOT_SIGMA_DEG
    check_rays(fit, truth)


def test_gross_outliers_are_dropped():
    truth, rng = perturbed(6)
    measured = with_noise(predicted_wall_points(truth, FIT_GRID), SPOT_SIGMA_DEG, rng)
    bad = rng.choice(FIT_GRID.shape[0], 6, replace=False)
    measured[bad] = with_noise(measured[bad], 2.0, rng)  # reflections, wrong blobs: degrees off
    fit = fit_laser_frame(FIT_GRID, measured, initial=NOMINAL)
    assert not fit.inliers[bad].any()
    assert fit.n_used >= FIT_GRID.shape[0] - len(bad) - 1
    assert fit.rms_deg == pytest.approx(expected_rms(SPOT_SIGMA_DEG, fit.n_used, 12), rel=0.15)
    assert np.all(fit.residuals_deg[bad] > 5 * SPOT_SIGMA_DEG)
    check_rays(fit, truth)


def test_fixed_nonlinearity_keeps_the_initial_cubic_terms():
    truth, rng = perturbed(7)
    truth = replace(truth, nonlinearity=NOMINAL.nonlinearity)
    measured = with_noise(predicted_wall_points(truth, FIT_GRID), SPOT_SIGMA_DEG, rng)
    fit = fit_laser_frame(FIT_GRID, measured, initial=NOMINAL, fix_nonlinearity=True)
    assert fit.scanner.nonlinearity == NOMINAL.nonlinearity
    assert len(fit.parameter_names) == 10 and fit.covariance.shape == (10, 10)
    check_rays(fit, truth)


def test_a_grid_no_wider_than_16000_cannot_promise_the_acceptance():
    """The design first proposed (+-16000, 11 x 11, 0.02 degree spots): the distance along the beam and
    the gains trade off, and the fit's own uncertainty says that its rays are not good enough."""
    commands = grid(16000, 11)
    for seed in (0, 1, 2):
        truth, rng = perturbed(seed)
        measured = with_noise(predicted_wall_points(truth, commands), 0.02, rng)
        fit = fit_laser_frame(commands, measured, initial=NOMINAL)
        assert fit.rms_deg == pytest.approx(expected_rms(0.02, commands.shape[0], 12), rel=0.2)
        predicted = float(np.sqrt(np.mean(ray_uncertainty_deg(fit, SCAN) ** 2)))
        assert predicted > ACCEPT_RMS_DEG  # about 0.15 degrees
        err = ray_errors_deg(fit.scanner, truth, SCAN).direction_deg
        assert np.sqrt(np.mean(err**2)) < 3.5 * predicted


def test_a_turn_about_the_y_mirror_axis_is_invisible():
    """Why the fit turns the scanner only about y' and z': turning it by a about the y mirror's axis
    (x' through the y mirror's pivot) and that mirror back by a / 2 gives exactly the same rays."""
    a = 0.05
    pivot = NOMINAL.position + NOMINAL.rotation @ np.array([0.0, NOMINAL.separation, 0.0])
    turn = rotation_from_vector(a * NOMINAL.rotation[:, 0])
    turned = TwoMirrorScanner(
        position=pivot + turn @ (NOMINAL.position - pivot),
        rotation=turn @ NOMINAL.rotation,
        separation=NOMINAL.separation,
        gain=NOMINAL.gain,
        offset=(NOMINAL.offset[0], NOMINAL.offset[1] + a / 2),
        nonlinearity=NOMINAL.nonlinearity,
    )
    err = ray_errors_deg(turned, NOMINAL, FIT_GRID)
    assert err.direction_deg.max() < 1e-9 and err.origin_distance.max() < 1e-12


def test_predicted_wall_points_are_where_the_rays_leave_the_sphere():
    origins, directions = NOMINAL.rays(FIT_GRID[:, 0], FIT_GRID[:, 1])
    points = predicted_wall_points(NOMINAL, FIT_GRID)
    assert np.linalg.norm(points, axis=1) == pytest.approx(1.0, abs=1e-12)
    along = points - origins
    t = np.einsum("ij,ij->i", along, directions)
    assert np.all(t > 1.5)  # the far wall, 1.8-1.9 radii on, not the entry just 0.04 from the mirror
    assert np.linalg.norm(along - t[:, None] * directions, axis=1).max() < 1e-12
    inside = replace(NOMINAL, position=np.array([0.1, 0.0, 0.0]))
    points = predicted_wall_points(inside, FIT_GRID)
    o, d = inside.rays(FIT_GRID[:, 0], FIT_GRID[:, 1])
    assert np.all(np.einsum("ij,ij->i", points - o, d) > 0)


def test_bad_inputs_are_refused():
    points = predicted_wall_points(NOMINAL, FIT_GRID)
    with pytest.raises(InputError, match=r"\(N, 2\)"):
        fit_laser_frame(FIT_GRID[:, :1], points, initial=NOMINAL)
    with pytest.raises(InputError, match="wall points"):
        fit_laser_frame(FIT_GRID, points[:-1], initial=NOMINAL)
    with pytest.raises(InputError, match="at least"):
        fit_laser_frame(FIT_GRID[:10], points[:10], initial=NOMINAL)


def test_virtual_stage_end_to_end():
    """Empty sphere, a galvo off in every config key: frames -> spots -> wall points -> fit, vs the truth."""
    galvo = {
        "standoff": 0.055,
        "mirror_separation_m": 0.015,
        "gain_x_deg": 12.6,
        "gain_y_deg": 11.5,
        "offset_x_deg": 1.2,
        "offset_y_deg": -0.8,
        "nonlinearity_x": 0.03,
        "nonlinearity_y": -0.02,
        "yaw_deg": 1.5,
        "pitch_deg": -2.0,
        "roll_deg": 3.0,
    }
    instrument = build_virtual_stage(stage_config({"scene": "empty", "galvo": galvo}))
    instrument.connect()
    try:
        truth_file = calibration_for(instrument)
        fc, cam = truth_file["fisheye"], truth_file["camera"]
        calib = FisheyeCalibration(
            width=fc["width"],
            height=fc["height"],
            cx=fc["cx"],
            cy=fc["cy"],
            radius=fc["radius"],
            roll=math.radians(fc["roll_deg"]),
            radial=tuple(fc["radial"]),
        )
        ports = [
            Port(p["name"], tuple(p["direction"]), math.radians(p["half_angle_deg"]))
            for p in truth_file["sphere"]["ports"]
        ]
        valid = fisheye.valid_mask(calib) & ~fisheye.port_mask(calib, ports)
        saturation = cam["saturation_dn"] - cam["black_level_dn"]
        instrument.laser.set_enabled(True)
        instrument.camera.set_exposure(3e-7)  # the spot's peak at ~40 % of the range: no clipping
        spots = []
        for x, y in FIT_GRID:
            instrument.galvo.move(int(x), int(y))
            instrument.galvo.wait_settled()
            image = instrument.camera.grab().image.astype(np.float64) - cam["black_level_dn"]
            spots.append(find_laser_spot(image, valid=valid, saturation=saturation))
    finally:
        instrument.close()
    assert all(s is not None and s.quality == "good" for s in spots)
    rows = np.array([s.row for s in spots])
    cols = np.array([s.col for s in spots])
    fit = fit_laser_frame(FIT_GRID, fisheye.pixel_to_direction(calib, rows, cols), initial=NOMINAL)
    assert fit.n_used >= FIT_GRID.shape[0] - 1
    # The spot budget (test_laser_spot): 0.0045 px per axis, at most 1.0 degree/px over this grid.
    assert fit.rms_deg < math.sqrt(2) * 0.0045
    check_rays(fit, TwoMirrorScanner.from_dict(truth_file["laser_frame"]))
