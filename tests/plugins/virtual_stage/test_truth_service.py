"""The plugin's ``truth`` extra and the area-averaged quadrature of ``StageTruth.render``."""

from __future__ import annotations

import math

import numpy as np

from dualstage.instrument.environment import EnvironmentMap
from dualstage.instrument.plugin import PluginKind
from dualstage.instrument.registry import PluginRegistry
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage
from dualstage.plugins.virtual_stage.truth import StageTruth
from dualstage.plugins.virtual_stage.truth_service import DatasetTruth

from .conftest import SMALL_CAMERA

ALBEDO = np.array([0.80, 0.60, 0.45])


def _hit_normal(o: np.ndarray, d: np.ndarray, radius: float = 0.16) -> np.ndarray:
    b = o @ d
    return (o + (-b - math.sqrt(b * b - (o @ o - radius**2))) * d) / radius


def test_a_sun_smaller_than_a_quadrature_texel_lights_a_diffuse_ball_exactly() -> None:
    # A 0.5-degree sun of unit normal irradiance at 40 degrees elevation: the ball reads albedo/pi cos.
    env = EnvironmentMap.load("builtin:directional?angle=0.5&elevation=40&azimuth=30", size=512)
    truth = StageTruth(stage_config({"scene": "diffuse-sphere", "camera": SMALL_CAMERA}))
    o, d = truth.rays(np.array([0.0, 3000.0, -2500.0]), np.array([0.0, 2000.0, 1500.0]))
    el, az = math.radians(40), math.radians(30)
    sun = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    expected = np.array([ALBEDO / math.pi * max(0.0, _hit_normal(o[p], d[p]) @ sun) for p in range(3)])
    averaged = truth.render(o, d, env.radiance, at="infinity", grid_environment=env.fisheye_radiance)
    # Energy is kept per texel; what remains is cos varying over the sun's texel (0.5 degree, so up to
    # ~1 % at grazing light) and the quadrature of the ball's visibility. Measured 0.04 %.
    np.testing.assert_allclose(averaged, expected, rtol=2e-3)
    # Point look-ups at texel centres miss the sun or weight it by the wrong solid angle (+15 % here).
    pointwise = truth.render(o, d, env.radiance, at="infinity")
    assert np.max(np.abs(pointwise / expected - 1)) > 0.1


def test_the_registry_offers_the_truth_of_a_recorded_description() -> None:
    instrument = build_virtual_stage(stage_config({"scene": "mirror-sphere", "camera": SMALL_CAMERA}))
    spec = PluginRegistry().spec("virtual-stage", PluginKind.INSTRUMENT)
    renderer = spec.extras["truth"](instrument.describe())
    assert isinstance(renderer, DatasetTruth)
    white = EnvironmentMap(np.ones((32, 64, 3)), "latlong")
    o, d = renderer.truth.rays(np.array([0.0, 30000.0]), np.array([0.0, 0.0]))
    # The mirror ball reflects 0.9 of a white room; a ray that misses sees the wall itself.
    np.testing.assert_allclose(renderer.render(o, d, white), [[0.9] * 3, [1.0] * 3], rtol=1e-6)
