"""The laser frame and the lens's radial correction fitted together, on synthetic spots of known truth.

Spots: the true scanner's wall points projected through the true lens, plus 0.01 px of Gaussian noise per
axis (about 3x what the virtual stage's spot centroids show, 0.0036 px rms in the calibration test). The
fit starts from the nominal scanner and the nominal lens, as a rig starts from its design.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from dualstage.processing import fisheye
from dualstage.processing.errors import InputError
from dualstage.processing.fisheye import FisheyeCalibration
from dualstage.processing.fisheye_fit import CircleFit, port_edge_scale
from dualstage.processing.laser_frame_fit import fit_laser_frame, predicted_wall_points, ray_errors_deg
from dualstage.processing.laser_lens_fit import fit_laser_frame_and_lens, radial_error_px

from .test_laser_frame_fit import FIT_GRID, NOMINAL, SCAN, perturbed

PORT = math.radians(4.0)  # the camera port's half-angle: the lit edge lies at g(s_port) R
NOISE_PX = 0.01
NOMINAL_RADIAL = (0.015, -0.008)


def _circle(lens: FisheyeCalibration) -> CircleFit:
    """What ``fit_image_circle`` reports for ``lens``: centre and the lit edge (the radius it derives with
    the nominal lens is not used by the joint fit, which re-derives it)."""
    edge = lens.radius * port_edge_scale(PORT, lens.radial)
    return CircleFit(
        cx=lens.cx,
        cy=lens.cy,
        radius=edge / port_edge_scale(PORT, NOMINAL_RADIAL),
        edge_radius=edge,
        residual_rms_px=0.1,
        points=np.zeros((0, 2)),
        rejected=0,
        width=lens.width,
        height=lens.height,
    )


def _spots(seed: int, noise_px: float = NOISE_PX):
    rng = np.random.default_rng(50 + seed)
    truth, _ = perturbed(seed)
    lens = FisheyeCalibration(
        width=384,
        height=384,
        cx=193.6,
        cy=190.8,
        radius=186.0,
        roll=math.radians(1.2),
        radial=(0.015 + rng.uniform(-0.02, 0.02), -0.008 + rng.uniform(-0.015, 0.015)),
    )
    rows, cols = fisheye.direction_to_pixel(lens, predicted_wall_points(truth, FIT_GRID))
    rows = rows + rng.normal(0.0, noise_px, rows.shape)
    cols = cols + rng.normal(0.0, noise_px, cols.shape)
    return truth, lens, rows, cols


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_lens_and_the_rays_are_recovered_from_the_nominal_design(seed):
    truth, lens, rows, cols = _spots(seed)
    fit = fit_laser_frame_and_lens(
        FIT_GRID,
        rows,
        cols,
        _circle(lens),
        roll=lens.roll,
        initial=NOMINAL,
        radial=NOMINAL_RADIAL,
        camera_port_half_angle=PORT,
    )
    rays = ray_errors_deg(fit.laser.scanner, truth, SCAN).direction_deg
    error = np.asarray(fit.fisheye.radial) - np.asarray(lens.radial)
    rms = float(np.sqrt(np.mean(rays**2)))
    print(
        f"seed {seed}: radial error {error} (+-{fit.radial_uncertainty}), rays {rms:.4f} rms "
        f"{rays.max():.4f} max deg, {fit.residual_rms_px:.4f} px"
    )
    # the pixels are explained to their noise (2 axes: rms distance sqrt(2) sigma), within 10 %
    assert abs(fit.residual_rms_px / (math.sqrt(2) * NOISE_PX) - 1) < 0.1
    # each coefficient within 5 of its own reported sigmas, and those small: the lens is pinned down
    assert np.all(np.abs(error) < 5 * np.asarray(fit.radial_uncertainty))
    assert radial_error_px(fit.fisheye, lens) < 0.05
    assert abs(fit.fisheye.radius / lens.radius - 1) < 1e-4
    assert np.sqrt(np.mean(rays**2)) < 0.05 and rays.max() < 0.1
    # the lens term is what made the difference (seed 2's lens is within 0.3 px of the nominal one)
    nominal_off_px = radial_error_px(lens, replace(lens, radial=NOMINAL_RADIAL))
    assert fit.nominal_rms_deg > (5 if nominal_off_px > 0.5 else 1.5) * fit.laser.rms_deg


def test_without_lens_terms_it_is_the_laser_frame_fit_through_the_given_lens():
    # Noiseless spots: both fits reach the truth (with noise they weigh pixels and angles differently).
    truth, lens, rows, cols = _spots(0, noise_px=0.0)
    fit = fit_laser_frame_and_lens(
        FIT_GRID,
        rows,
        cols,
        _circle(lens),
        roll=lens.roll,
        initial=NOMINAL,
        radial=lens.radial,
        terms=0,
        camera_port_half_angle=PORT,
    )
    alone = fit_laser_frame(FIT_GRID, fisheye.pixel_to_direction(lens, rows, cols), initial=NOMINAL)
    assert fit.fisheye.radial == lens.radial
    for scanner in (fit.laser.scanner, alone.scanner):
        assert ray_errors_deg(scanner, truth, SCAN).direction_deg.max() < 1e-4


def test_mismatched_spots_are_an_input_error():
    _, lens, rows, cols = _spots(0)
    with pytest.raises(InputError, match="must match"):
        fit_laser_frame_and_lens(FIT_GRID, rows[:-1], cols, _circle(lens), roll=0.0, initial=NOMINAL)
    with pytest.raises(InputError, match="terms"):
        fit_laser_frame_and_lens(FIT_GRID, rows, cols, _circle(lens), roll=0.0, initial=NOMINAL, terms=7)
