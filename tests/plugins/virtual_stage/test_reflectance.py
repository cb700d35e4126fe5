"""The ray-traced reflectance functions against analytic truths: energy, directions, shadows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.reflectance import PixelGeometry, ReflectanceRenderer
from dualstage.plugins.virtual_stage.scenes import build_scene
from dualstage.plugins.virtual_stage.simulated_rig import Optics
from dualstage.processing import fisheye
from dualstage.processing.fisheye import FisheyeCalibration

# An ideal grid with no ports and nothing hiding the wall: every watt that reaches the wall is counted.
CALIB = FisheyeCalibration.centred(320)


def _renderer(scene: str, samples: int = 24) -> ReflectanceRenderer:
    built = build_scene(scene)
    pixels = PixelGeometry.build(CALIB, (), build_scene("empty"))
    return ReflectanceRenderer(built, pixels, beam_radius=0.5e-3 / 0.7, divergence=1e-3, beam_samples=samples)


def _integral(r: ReflectanceRenderer, values: np.ndarray) -> np.ndarray:
    return r.pixels.solid_angle @ values.astype(np.float64)


RAY_ORIGIN = np.array([1.04, 0.0, 0.28])


def _towards(point: tuple[float, float, float]) -> np.ndarray:
    d = np.asarray(point) - RAY_ORIGIN
    return d / np.linalg.norm(d)


@pytest.mark.parametrize(
    ("scene", "expected"),
    [
        ("empty", (1.0, 1.0, 1.0)),  # the spot has unit integral
        ("diffuse-sphere", (0.80, 0.60, 0.45)),  # a Lambertian ball scatters its albedo
        ("mirror-sphere", (0.90, 0.90, 0.90)),  # one specular bounce of reflectance 0.9
        ("glass-sphere", (1.0, 1.0, 1.0)),  # lossless dielectric: everything leaves eventually
    ],
)
def test_energy_reaching_the_wall(scene: str, expected: tuple[float, float, float]) -> None:
    r = _renderer(scene)
    for target in ((0.0, 0.0, 0.0), (0.03, 0.08, 0.1), (0.0, -0.12, -0.05)):
        values = r.reflectance(RAY_ORIGIN, _towards(target))
        # Pixel-centre quadrature of a smooth lobe over 320 px: 1e-4; glass paths dropped below 1e-6 each.
        np.testing.assert_allclose(_integral(r, values), expected, rtol=1e-3)


def test_glossy_ball_conserves_less_than_it_receives() -> None:
    r = _renderer("glossy-sphere")
    total = _integral(r, r.reflectance(RAY_ORIGIN, _towards((0.0, 0.05, 0.05))))
    base = 0.96 * np.array([0.70, 0.15, 0.10])
    assert np.all(total > base) and np.all(total < base + 0.08)


def test_diffuse_ball_matches_the_closed_form() -> None:
    # R(P) = (albedo / pi) cos(theta_o) cos(theta_P) / |P - x|^2 at the hit point x, exactly.
    r = _renderer("diffuse-sphere")
    d = _towards((0.0, 0.0, 0.0))
    values = r.reflectance(RAY_ORIGIN, d).astype(np.float64)
    b = RAY_ORIGIN @ d
    t = -b - math.sqrt(b * b - (RAY_ORIGIN @ RAY_ORIGIN - 0.16**2))
    x = RAY_ORIGIN + t * d
    n = x / 0.16
    span = r.pixels.walls - x
    dist = np.linalg.norm(span, axis=1)
    w = span / dist[:, None]
    expected = np.clip(w @ n, 0, None) * np.einsum("ij,ij->i", w, r.pixels.walls) / dist**2 / math.pi
    np.testing.assert_allclose(values[:, 0], 0.80 * expected, rtol=2e-6, atol=1e-7)


def test_empty_sphere_spot_lands_where_the_ray_meets_the_wall() -> None:
    r = _renderer("empty", samples=1)
    d = _towards((0.1, -0.2, 0.0))
    values = r.reflectance(RAY_ORIGIN, d)[:, 1]
    b = RAY_ORIGIN @ d
    hit = RAY_ORIGIN + (-b + math.sqrt(b * b - (RAY_ORIGIN @ RAY_ORIGIN - 1))) * d
    rows, cols = np.nonzero(r.pixels.valid)
    weights = values * r.pixels.solid_angle
    centroid = np.array([weights @ (rows + 0.5), weights @ (cols + 0.5)]) / weights.sum()
    expected = np.array(fisheye.direction_to_pixel(CALIB, hit[None, :])).ravel()
    # The spot is a Gaussian of 0.5 px rms on a curved mapping: its centroid sits within 0.05 px.
    np.testing.assert_allclose(centroid, expected, atol=0.05)


def test_mirror_ball_reflects_the_beam_by_the_law_of_reflection() -> None:
    r = _renderer("mirror-sphere")
    d = _towards((0.0, 0.05, 0.09))
    values = r.reflectance(RAY_ORIGIN, d).astype(np.float64)[:, 0]
    b = RAY_ORIGIN @ d
    x = RAY_ORIGIN + (-b - math.sqrt(b * b - (RAY_ORIGIN @ RAY_ORIGIN - 0.16**2))) * d
    n = x / 0.16
    out = d - 2 * (d @ n) * n
    bo = x @ out
    wall = x + (-bo + math.sqrt(bo * bo - (x @ x - 1))) * out
    weights = values * r.pixels.solid_angle
    centroid = (weights @ r.pixels.walls) / weights.sum()
    # The 1 mm beam spreads by ~0.4 degrees off the 11 cm ball; its centroid stays on the reflected ray.
    angle = math.degrees(math.acos(min(1.0, centroid @ wall / np.linalg.norm(centroid))))
    assert angle < 0.05


def test_sphere_on_plane_casts_hard_shadows() -> None:
    # Laser on the floor beside the ball: wall points behind the ball (seen from the hit point) get nothing.
    r = _renderer("sphere-on-plane")
    d = _towards((0.0, -0.16, -0.10))
    values = r.reflectance(RAY_ORIGIN, d)[:, 0]
    t = (-0.10 - RAY_ORIGIN[2]) / d[2]
    x = RAY_ORIGIN + t * d
    span = r.pixels.walls - x
    dist = np.linalg.norm(span, axis=1)
    w = span / dist[:, None]
    b = w @ x
    disc = b * b - (x @ x - 0.10**2)
    behind_ball = (disc > 0) & (-b - np.sqrt(np.clip(disc, 0, None)) > 0)
    above = w[:, 2] > 0
    assert np.all(values[behind_ball & above] == 0)
    lit = above & ~behind_ball
    assert np.all(values[lit] > 0)
    # The shadow is a sizeable region, and its edge is sharp: lit neighbours sit right beside it.
    assert behind_ball.sum() > 500


def test_camera_cannot_see_the_wall_behind_the_object() -> None:
    optics = Optics(stage_config({"scene": "diffuse-sphere"}))
    pixels = optics.pixels
    hidden = pixels.seen_object >= 0
    # Rays from the pole graze a ball of radius a at the centre when sin(phi) = a: fisheye.object_mask.
    expected = fisheye.object_mask(optics.calib, 0.16)[pixels.valid]
    assert np.count_nonzero(hidden != expected) <= 0.01 * np.count_nonzero(expected)


@pytest.mark.parametrize("scene", ["sphere-on-plane", "still-life"])
def test_scenes_with_several_objects_lose_light_only_where_they_should(scene: str) -> None:
    # Diffuse surfaces absorb (1 - albedo) and light between objects is not followed, so the wall gets
    # at most the beam's power; a ray into the gaps still lights the wall with all of it.
    r = _renderer(scene)
    for target in ((0.0, 0.0, 0.0), (-0.08, -0.05, -0.04), (0.06, -0.08, -0.045), (0.2, 0.2, -0.09)):
        total = _integral(r, r.reflectance(RAY_ORIGIN, _towards(target)))
        assert np.all(total > 0.05) and np.all(total <= 1.0 + 1e-3), (target, total)
    total = _integral(r, r.reflectance(RAY_ORIGIN, _towards((0.0, 0.6, 0.6))))
    np.testing.assert_allclose(total, 1.0, rtol=1e-3)
