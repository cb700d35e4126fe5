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
