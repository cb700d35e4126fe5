"""Relighting spots at full resolution: the window's share of the dot product, and the filtered look-up."""

from __future__ import annotations

import numpy as np
import pytest

from dualstage.processing import fisheye
from dualstage.processing.fisheye import FisheyeCalibration
from dualstage.processing.spot_relight import (
    FILTER_SAMPLES,
    _unit_gaussian,
    footprint_radiance,
    texel_index,
    window_light,
    window_texels,
)


def test_window_light_is_the_windows_excess_in_the_dot_product() -> None:
    rng = np.random.default_rng(1)
    h = w = 12
    measured = rng.uniform(size=h * w) > 0.1
    texels = np.stack(np.divmod(np.arange(h * w), w), axis=1)
    index = texel_index(h, w, texels, measured)
    field = rng.uniform(size=(2, h * w, 3))
    lighting = rng.uniform(size=(3, h * w, 3))
    centres = np.array([[[5, 6], [0, 11]], [[7, 2], [3, 3]]])
    background = rng.uniform(size=(2, 2, 3))
    windows = window_texels(index, centres, 2.0)
    got = window_light(field, lighting, windows, background)
    for p in range(2):
        for s in range(2):
            cr, cc = centres[p, s]
            want = np.zeros((3, 3))
            for r in range(h):
                for c in range(w):
                    n = r * w + c
                    if (r - cr) ** 2 + (c - cc) ** 2 <= 4 and measured[n]:
                        want += (field[p, n] - background[p, s]) * lighting[:, n]
            np.testing.assert_allclose(got[:, p, s], want, rtol=1e-12)


def test_the_filter_is_a_unit_gaussian() -> None:
    g = _unit_gaussian(FILTER_SAMPLES)
    assert g.shape == (FILTER_SAMPLES, 2)
    np.testing.assert_allclose(g.mean(axis=0), 0.0, atol=1e-15)
    assert (g**2).sum(axis=1).mean() / 2 == pytest.approx(1.0, rel=1e-12)
    # Isotropic: the same variance along both axes and no correlation.
    np.testing.assert_allclose(g.T @ g / FILTER_SAMPLES, np.eye(2), atol=1e-12)


def test_the_footprint_lookup_samples_the_spots_own_shape_on_the_fisheye() -> None:
    calib = FisheyeCalibration.centred(192)

    def pixel_moments(d: np.ndarray) -> np.ndarray:
        """A 'radiance' that is the sample's own fisheye position: its mean gives the samples' moments."""
        rows, cols = fisheye.direction_to_pixel(calib, d)
        return np.stack([rows, cols, (rows - 60.3) * (cols - 121.7)], axis=1)

    positions = np.array([[60.3, 121.7]])
    still = footprint_radiance(pixel_moments, calib, positions, np.zeros((1, 3)))
    np.testing.assert_allclose(still[0, :2], positions[0], atol=1e-9)
    # A streak: 0.8 px^2 along the columns, 0.05 along the rows, correlated.
    spread = np.array([[0.05, 0.12, 0.8]])
    mean = footprint_radiance(pixel_moments, calib, positions, spread)
    np.testing.assert_allclose(mean[0, :2], positions[0], atol=1e-9)
    assert mean[0, 2] == pytest.approx(0.12, rel=1e-9)


def test_an_environment_looked_up_at_a_spot_is_the_environment_there() -> None:
    calib = FisheyeCalibration.centred(192)

    def sky(d: np.ndarray) -> np.ndarray:
        return np.stack([1.0 + d[:, 2], 2.0 + d[:, 0], 3.0 + d[:, 1]], axis=1)

    positions = np.array([[40.5, 90.25], [96.0, 20.0]])
    at = fisheye.pixel_to_direction(calib, positions[:, 0], positions[:, 1])
    looked = footprint_radiance(sky, calib, positions, np.zeros((2, 3)))
    np.testing.assert_allclose(looked, sky(at), rtol=1e-12)


def test_a_sharp_edge_across_the_footprint_takes_the_gaussians_share() -> None:
    """The sun's edge across a glint: the filtered look-up of a step must be the Gaussian's own share,
    Phi(offset / sigma), for any offset and angle of the edge, within a sunflower's discrepancy for a
    straight edge, N^(-2/3) (0.025 at 256; measured 0.012). Three rings of 8 samples, the first filter,
    missed it by 0.066 here (and by 16 % on a glint under the sun): its share jumps as the edge passes a
    ring's samples."""
    import math  # noqa: PLC0415

    calib = FisheyeCalibration.centred(384)
    centre = np.array([[150.0, 170.0]])
    sigma = 0.6  # px, the size of a glint's footprint on the virtual stage
    worst = 0.0
    for angle in np.linspace(0.0, math.pi, 7, endpoint=False):
        normal = np.array([math.cos(angle), math.sin(angle)])
        for offset in np.linspace(-1.5, 1.5, 13):

            def step(d: np.ndarray, normal: np.ndarray = normal, offset: float = offset) -> np.ndarray:
                rows, cols = fisheye.direction_to_pixel(calib, d)
                side = (rows - centre[0, 0]) * normal[0] + (cols - centre[0, 1]) * normal[1] > offset * sigma
                return np.repeat(side[:, None].astype(np.float64), 3, axis=1)

            got = footprint_radiance(step, calib, centre, np.array([[sigma**2, 0.0, sigma**2]]))[0, 0]
            want = 0.5 * math.erfc(offset / math.sqrt(2.0))
            worst = max(worst, abs(got - want))
    print(f"worst edge share error: {worst:.4f}")
    assert worst <= FILTER_SAMPLES ** (-2.0 / 3.0)
