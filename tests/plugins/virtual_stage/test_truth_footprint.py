"""The truth at the laser beam's footprint: its coverage, and the render at the map's own resolution.

Rays are placed by hand about the ball (radius 0.16 at the centre), parallel to +x from just outside the
sphere (1.04 radii from the centre, as the galvo is), so that each case has a closed form.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import erfc

from dualstage.instrument.environment import EnvironmentMap
from dualstage.plugins.virtual_stage.beam import beam_rays
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.truth import StageTruth
from dualstage.plugins.virtual_stage.truth_service import DatasetTruth

from .conftest import SMALL_CAMERA

BALL = 0.16
START = 1.04  # the galvo's distance from the centre: the beam has diverged over this much to the ball
A = np.array([0.3, -0.5, 0.4])


def _truth(scene: str) -> DatasetTruth:
    return DatasetTruth(stage_config({"scene": scene, "camera": SMALL_CAMERA}))


@pytest.fixture(scope="module")
def sky() -> EnvironmentMap:
    # A sun of 3 degrees in a sky: fine detail that the stage's 160 px fisheye blurs.
    return EnvironmentMap.load("builtin:sun-sky", size=256, rotation=np.eye(3))


def _rays(offsets: np.ndarray, angle: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Rays along +x passing ``offsets`` from the centre, toward (0, cos angle, sin angle)."""
    side = np.array([0.0, math.cos(angle), math.sin(angle)])
    origins = np.array([-START, 0.0, 0.0]) + offsets[:, None] * side
    return origins, np.tile([1.0, 0.0, 0.0], (offsets.size, 1))


def _beam(truth: StageTruth, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    laser = truth.config.laser
    return beam_rays(
        o,
        d,
        radius=0.5 * laser.beam_diameter_m / truth.config.sphere.radius_m,
        divergence=laser.divergence_mrad * 1e-3,
        count=truth.footprint_samples,
    )


def _ball_hits(o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Whether each ray (M, 3) of unit direction meets the ball, and where (garbage where not)."""
    b = np.einsum("ij,ij->i", o, d)
    disc = b * b - (np.einsum("ij,ij->i", o, o) - BALL**2)
    t = -b - np.sqrt(np.clip(disc, 0.0, None))
    return disc > 0.0, o + t[:, None] * d


def _wall(o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Where rays (M, 3) of unit direction leave the unit sphere."""
    b = np.einsum("ij,ij->i", o, d)
    t = -b + np.sqrt(b * b - (np.einsum("ij,ij->i", o, o) - 1.0))
    return o + t[:, None] * d


def test_coverage_across_the_ball_edge_is_the_gaussian_beams_erfc() -> None:
    truth = _truth("mirror-sphere").truth
    laser = truth.config.laser
    # The beam's 1/e^2 radius at the ball: its waist at the galvo plus the divergence's half-angle times
    # the distance (beam_rays tilts each ray in proportion to its offset).
    w = 0.5 * laser.beam_diameter_m / truth.config.sphere.radius_m + START * 0.5e-3 * laser.divergence_mrad
    n = truth.footprint_samples
    # Sampling: on the beam's sunflower pattern a straight edge's share is within n^(-2/3) of the
    # Gaussian's (worst over offsets and edge angles). Curvature: the ball's outline bulges from a straight
    # edge by y^2 / 2r, on average (w/2)^2 / 2r over the beam, which moves the share by at most the
    # profile's density there, sqrt(2/pi) / w, times that: sqrt(2/pi) w / 8r. Measured 0.0044.
    tolerance = n ** (-2 / 3) + math.sqrt(2 / math.pi) * w / (8 * BALL)
    offsets = BALL + w * np.linspace(-3.0, 3.0, 61)
    expected = 0.5 * erfc(math.sqrt(2.0) * (offsets - BALL) / w)
    for angle in (0.0, 0.7, 2.0):
        got = truth.coverage(*_rays(offsets, angle))
        assert np.max(np.abs(got - expected)) < tolerance
    np.testing.assert_array_equal(truth.coverage(*_rays(np.array([0.0, 0.1, 0.3]))), [1.0, 1.0, 0.0])


def test_the_empty_sphere_covers_nothing_and_glass_counts_as_covering() -> None:
    empty = _truth("empty")
    np.testing.assert_array_equal(empty.coverage(*_rays(np.array([0.0, 0.1, 0.5]))), 0.0)
    glass = _truth("glass-sphere")
    np.testing.assert_array_equal(glass.coverage(*_rays(np.array([0.0, 0.15]))), 1.0)


def test_full_resolution_empty_sphere_is_the_map_along_each_ray(sky) -> None:
    truth = _truth("empty")
    x, y = np.meshgrid(np.linspace(-25000, 25000, 5), np.linspace(-25000, 25000, 5))
    o, d = (a.reshape(-1, 3) for a in truth.truth.rays(x, y))
    wall = truth.render(o, d, sky, resolution="full")
    np.testing.assert_allclose(wall, sky.radiance(_wall(o, d)), rtol=1e-12)
    infinity = truth.render(o, d, sky, resolution="full", at="infinity")
    np.testing.assert_allclose(infinity, sky.radiance(d), rtol=1e-12)


@pytest.mark.parametrize("offset", [0.05, 0.155, BALL])  # well inside, at the rim, on the edge
def test_full_resolution_mirror_ball_is_its_beam_reflected(sky, offset) -> None:
    truth = _truth("mirror-sphere")
    o, d = _rays(np.array([offset]), angle=0.4)
    bo, bd = _beam(truth.truth, o[0], d[0])
    hit, points = _ball_hits(bo, bd)
    normals = points / BALL
    reflected = bd - 2.0 * np.einsum("ij,ij->i", bd, normals)[:, None] * normals
    mirrored = 0.9 * sky.radiance(_wall(points[hit], reflected[hit]))
    direct = sky.radiance(_wall(bo[~hit], bd[~hit]))
    n = bo.shape[0]
    expected = (mirrored.sum(axis=0) + direct.sum(axis=0)) / n
    np.testing.assert_allclose(truth.render(o, d, sky, resolution="full")[0], expected, rtol=1e-9)
    # The object alone (premultiplied): the rays that meet no object are left out.
    alone = truth.render(o, d, sky, resolution="full", background=False)[0]
    np.testing.assert_allclose(alone, mirrored.sum(axis=0) / n, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(truth.coverage(o, d), hit.mean())
    if offset == BALL:
        assert 0.3 < hit.mean() < 0.7  # the edge splits the beam: the pixel is the mix


def test_a_partly_covered_diffuse_edge_is_the_coverage_weighted_mix() -> None:
    # Under L = 1 + a . d at infinity a diffuse ball reads albedo (1 + 2/3 a . n), linear in n, so the
    # beam's covered share reads albedo (1 + 2/3 a . mean n) and the rest the environment along its rays.
    truth = _truth("diffuse-sphere").truth
    albedo = np.array([0.80, 0.60, 0.45])
    for offset in (BALL, BALL + 4e-4):
        o, d = _rays(np.array([offset]), angle=1.1)
        bo, bd = _beam(truth, o[0], d[0])
        hit, points = _ball_hits(bo, bd)
        c = hit.mean()
        assert 0.1 < c < 0.9
        ball = albedo * (1.0 + 2.0 / 3.0 * A @ (points[hit] / BALL).mean(axis=0))
        wall = 1.0 + (bd[~hit] @ A).mean()
        got = truth.render(o, d, _linear_env, at="infinity", footprint=True)[0]
        # 2e-3: the quadrature (test_truth); the merged hit's normal is the mean one, renormalised.
        np.testing.assert_allclose(got, c * ball + (1.0 - c) * wall, rtol=2e-3)
        alone = truth.render(o, d, _linear_env, at="infinity", footprint=True, background=False)[0]
        np.testing.assert_allclose(alone, c * ball, rtol=2e-3)
        # The stage's own view of an edge is its beam's axis: all ball or all wall.
        axis = truth.render(o, d, _linear_env, at="infinity")[0]
        assert min(np.max(np.abs(axis - ball) / ball), np.max(np.abs(axis - wall) / wall)) < 2e-2


def test_full_resolution_diffuse_light_is_the_stage_quadrature(sky) -> None:
    truth = _truth("diffuse-sphere")
    o, d = _rays(np.array([0.0, 0.08, 0.14]), angle=0.3)
    np.testing.assert_allclose(
        truth.render(o, d, sky, resolution="full"), truth.render(o, d, sky), rtol=1e-12
    )
    with pytest.raises(ValueError, match="resolution: expected"):
        truth.render(o, d, sky, resolution="camera")  # type: ignore[arg-type]


def _linear_env(d: np.ndarray) -> np.ndarray:
    return np.repeat((1.0 + d @ A)[:, None], 3, axis=1)
