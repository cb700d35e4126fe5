"""Compact spots: found where a beam's light lands in a spot, measured to a fraction of a pixel, and never
found in a diffuse or glossy reflectance function."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import erf

from dualstage.processing.compact_spots import SpotImage, SpotRules, find_compact_spots, measure_window

SIZE = 64
#: A fisheye pixel of the virtual stage's 192 px camera is about 1.4 degrees: 6e-4 sr.
OMEGA = 6e-4


def _spot(energy: float, row: float, col: float, sigma: float) -> np.ndarray:
    """A pixel-integrated Gaussian spot of ``energy`` (sum of value * OMEGA) at (row, col), (H, W) per sr."""
    edges = np.arange(SIZE + 1, dtype=np.float64)

    def axis(centre: float) -> np.ndarray:
        return np.diff(0.5 * (1.0 + erf((edges - centre) / (math.sqrt(2.0) * sigma))))

    return energy * np.outer(axis(row), axis(col)) / OMEGA


def _image(values: np.ndarray, measured: np.ndarray | None = None) -> SpotImage:
    rgb = np.repeat(values[..., None], 3, axis=2) * np.array([1.0, 0.9, 0.8])
    mask = np.ones((SIZE, SIZE), dtype=bool) if measured is None else measured
    return SpotImage(np.where(mask[..., None], rgb, 0.0), np.full((SIZE, SIZE), OMEGA), mask)


def _smooth_floor() -> np.ndarray:
    """Diffuse light: 0.25 per sr, with a gentle gradient across the image."""
    rows, cols = np.mgrid[0:SIZE, 0:SIZE]
    return 0.25 * (1.0 + 0.3 * (rows - SIZE / 2) / SIZE + 0.2 * (cols - SIZE / 2) / SIZE)


def test_a_spot_over_diffuse_light_is_found_and_measured() -> None:
    values = _smooth_floor() + _spot(0.9, 30.3, 22.7, 0.5)
    spots = find_compact_spots(_image(values), SpotRules())
    assert len(spots) == 1
    m = spots[0].measure
    # The ring's median stands in for the floor under the window; the floor's gradient is linear, so its
    # median is the window's mean to the ring's asymmetry: a few 1e-4 of the beam.
    np.testing.assert_allclose(m.energy, 0.9 * np.array([1.0, 0.9, 0.8]), rtol=2e-3)
    # Centroid: the pixel box nearly cancels its sampling error at 0.5 px blur (laser_spot: 0.002 px).
    np.testing.assert_allclose(m.position, [30.3, 22.7], atol=0.01)
    # rms radius per axis of a pixel-integrated spot: sqrt(sigma^2 + 1/12).
    assert m.rms_px == pytest.approx(math.sqrt(0.25 + 1 / 12), rel=0.03)


def test_a_glossy_lobe_and_diffuse_light_hold_no_spot() -> None:
    rows, cols = np.mgrid[0:SIZE, 0:SIZE]
    # A GGX lobe of roughness 0.2 is ~20 degrees wide: ~6 px rms on a 1.4 degree/px fisheye; its peak, 40 per
    # sr, is far above the diffuse floor.
    lobe = 40.0 * np.exp(-((rows - 32.2) ** 2 + (cols - 30.6) ** 2) / (2 * 6.0**2))
    noise = np.random.default_rng(0).normal(0.0, 0.01, (SIZE, SIZE))
    assert find_compact_spots(_image(_smooth_floor() + lobe + noise), SpotRules()) == []
    assert find_compact_spots(_image(_smooth_floor() + noise), SpotRules()) == []


def test_spots_come_brightest_first_and_the_transmitted_window_is_left_out() -> None:
    values = (
        _smooth_floor() + _spot(0.9, 20.5, 20.5, 0.5) + _spot(0.04, 44.2, 40.1, 0.6) + _spot(1.0, 10, 50, 0.5)
    )
    spots = find_compact_spots(_image(values), SpotRules(), exclude=(10, 50))
    assert [s.centre for s in spots] == [(20, 20), (44, 40)]
    assert spots[1].measure.energy.mean() == pytest.approx(0.04 * 0.9, rel=0.02)


def test_a_faint_spot_under_the_energy_floor_is_not_a_spot() -> None:
    values = _smooth_floor() + _spot(0.002, 30.5, 30.5, 0.5)
    assert find_compact_spots(_image(values), SpotRules()) == []


def test_unmeasured_pixels_are_left_out_of_the_window() -> None:
    measured = np.ones((SIZE, SIZE), dtype=bool)
    measured[:, 31:] = False  # a port's edge right of the spot, inside its window
    values = _smooth_floor() + _spot(0.5, 30.5, 28.5, 0.5)
    m = measure_window(_image(values, measured), (30, 28), SpotRules())
    assert m.measured_share < 1.0
    assert m.energy.mean() == pytest.approx(0.5 * 0.9, rel=3e-3)
