"""The matte: where a ray meets the wall, where the fisheye sees that, and the coverage from what is there."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import erf

from dualstage.processing import fisheye
from dualstage.processing.beam_matte import alpha_of, expected_pixel, transmitted_spot, wall_exit
from dualstage.processing.compact_spots import SpotImage, SpotRules
from dualstage.processing.fisheye import FisheyeCalibration


def test_rays_leave_the_unit_sphere_along_their_direction() -> None:
    rng = np.random.default_rng(3)
    origins = rng.normal(size=(500, 3))
    origins *= (rng.uniform(0.0, 1.0, 500) / np.linalg.norm(origins, axis=1))[:, None]
    directions = rng.normal(size=(500, 3))
    exits = wall_exit(origins, directions)
    np.testing.assert_allclose(np.linalg.norm(exits, axis=1), 1.0, atol=1e-12)
    step = exits - origins
    unit = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    np.testing.assert_allclose(step / np.linalg.norm(step, axis=1, keepdims=True), unit, atol=1e-12)
    # From the laser port on the wall through the centre: the opposite point.
    np.testing.assert_allclose(wall_exit([1.0, 0.0, 0.0], [-2.0, 0.0, 0.0]), [-1.0, 0.0, 0.0], atol=1e-15)


def test_the_expected_pixel_sees_the_exit_point() -> None:
    calib = FisheyeCalibration.centred(192)
    origins = np.array([[0.97, 0.0, 0.26], [0.9, 0.3, 0.1]])
    directions = np.array([[-1.0, 0.05, -0.3], [-1.0, -0.2, -0.1]])
    pixel = expected_pixel(calib, origins, directions)
    seen = fisheye.pixel_to_direction(calib, pixel[:, 0], pixel[:, 1])
    np.testing.assert_allclose(seen, wall_exit(origins, directions), atol=1e-9)


def _edge_image(passed: float, *, hole: bool = False) -> SpotImage:
    """A transmitted spot of ``passed`` of the beam at (20.4, 20.6) over a diffuse floor (per sr)."""
    omega = np.full((40, 40), 6e-4)
    edges = np.arange(41, dtype=np.float64)

    def axis(c: float) -> np.ndarray:
        return np.diff(0.5 * (1.0 + erf((edges - c) / (math.sqrt(2.0) * 0.5))))

    values = 0.2 + passed * np.outer(axis(20.4), axis(20.6)) / omega
    measured = np.ones((40, 40), dtype=bool)
    if hole:
        measured[17:24, 17:24] = False  # the spot fell into a port
    rgb = np.where(measured[..., None], np.repeat(values[..., None], 3, axis=2), 0.0)
    return SpotImage(rgb, omega, measured)


@pytest.mark.parametrize("passed", [1.0, 0.62, 0.0])
def test_alpha_is_the_share_of_the_beam_that_did_not_reach_its_place(passed: float) -> None:
    centre, m = transmitted_spot(_edge_image(passed), (20.4, 20.6), SpotRules())
    assert centre == (20, 20)
    # The 2.5 px window about pixel (20, 20) misses the spot's tail beyond ~2.3 px of its centre:
    # exp(-2.3^2 / (2 * 0.5^2)) = 2.5e-5 of it (a pixel-boxed Gaussian's tail is a little thinner).
    assert alpha_of(m) == pytest.approx(1.0 - passed, abs=2.5e-5 * passed + 1e-9)


def test_alpha_is_unknown_where_the_place_is_not_seen() -> None:
    _, m = transmitted_spot(_edge_image(1.0, hole=True), (20.4, 20.6), SpotRules())
    assert math.isnan(alpha_of(m))
