"""sRGB transfer curve against the standard's reference points."""

import numpy as np
import pytest

from dualstage.processing import tonemap
from dualstage.processing.errors import InputError


def test_srgb_reference_points_and_round_trip():
    # IEC 61966-2-1: linear 0.5 encodes to 0.7354 (188 of 255); the curve is continuous at the knee.
    assert tonemap.srgb_encode(0.5) == pytest.approx(0.735357, abs=1e-6)
    assert tonemap.srgb_encode(0.0031308) == pytest.approx(0.0404499, abs=1e-6)
    x = np.linspace(0, 1, 1001)
    np.testing.assert_allclose(tonemap.srgb_decode(tonemap.srgb_encode(x)), x, atol=1e-12)


def test_display_exposure_doubles_per_ev():
    img = np.full((2, 2, 3), 0.25)
    assert tonemap.to_display_8bit(img, exposure_ev=1.0)[0, 0, 0] == 188
    with pytest.raises(InputError, match="finite"):
        tonemap.to_display_8bit(np.full((1, 1, 3), np.nan))


def test_auto_exposure_puts_the_99th_percentile_of_the_lit_pixels_at_white():
    rng = np.random.default_rng(3)
    lit = rng.uniform(0.1, 50.0, size=(40, 50, 3))
    image = np.concatenate([lit, np.zeros((40, 30, 3))], axis=1)  # a black backdrop does not count
    image[0, 0] = (1e6, 0.0, 0.0)  # a glint: one pixel of 2000 does not set the exposure
    ev = tonemap.auto_exposure_ev(image)
    scaled = lit.max(axis=2) * 2.0**ev
    scaled[0, 0] = 1e6 * 2.0**ev
    assert np.mean(scaled <= 1.0 + 1e-12) == pytest.approx(0.99, abs=1 / scaled.size)
    assert ev == pytest.approx(-np.log2(np.percentile(scaled / 2.0**ev, 99.0)), abs=1e-12)
    # the brightest channel decides: a saturated red pixel is not white in the others
    red = np.zeros((10, 10, 3))
    red[..., 0] = 4.0
    assert tonemap.auto_exposure_ev(red) == pytest.approx(-2.0)
    assert tonemap.auto_exposure_ev(2.0 * red) == pytest.approx(tonemap.auto_exposure_ev(red) - 1.0)


def test_auto_exposure_of_no_light_is_zero_and_bad_input_is_refused():
    assert tonemap.auto_exposure_ev(np.zeros((4, 4, 3))) == 0.0
    assert tonemap.auto_exposure_ev(-np.ones((4, 4, 3))) == 0.0  # residue below zero is not light
    with pytest.raises(InputError, match=r"\(H, W, 3\)"):
        tonemap.auto_exposure_ev(np.ones((4, 4)))
    with pytest.raises(InputError, match="percentile"):
        tonemap.auto_exposure_ev(np.ones((4, 4, 3)), percentile=0.0)
