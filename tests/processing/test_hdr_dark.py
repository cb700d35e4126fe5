"""``hdr.subtract_dark``: a measured dark frame in place of the uniform black level, clip decisions kept."""

import numpy as np
import pytest

from dualstage.processing.errors import InputError
from dualstage.processing.hdr import merge_linear, subtract_dark

BLACK, SAT = 64.0, 4095.0


def test_a_per_pixel_offset_is_replaced_by_the_black_level() -> None:
    rng = np.random.default_rng(5)
    offset = rng.uniform(50, 90, (2, 8, 8, 3)).round()  # black level plus fixed pattern, per exposure
    x = rng.uniform(10, 1000, (8, 8, 3))  # DN/s
    times = np.array([0.5, 2.0])
    frames = np.round(offset + x * times[:, None, None, None]).astype(np.uint16)
    corrected = subtract_dark(frames, offset, black_level=BLACK, saturation=SAT)
    assert corrected.dtype == np.float32 and corrected.shape == frames.shape
    merged = merge_linear(corrected, times, black_level=BLACK, saturation=SAT, gain=2.0, read_noise=0.0)
    np.testing.assert_allclose(merged.radiance, x, atol=0.5 / times[0])  # rounding to whole DN only


def test_clipping_is_decided_on_the_raw_value() -> None:
    frames = np.array([[[SAT, 4090.0, 100.0]]]).reshape(1, 1, 3)
    dark = np.array([[[80.0, 40.0, 70.0]]]).reshape(1, 1, 3)
    out = subtract_dark(frames, dark, black_level=BLACK, saturation=SAT)
    assert out[0, 0, 0] == SAT  # clipped stays clipped although dark > black
    assert out[0, 0, 1] < SAT  # 4090 - 40 + 64 would pass the clip: it must not become "clipped"
    assert out[0, 0, 2] == 100.0 - 70.0 + BLACK
    np.testing.assert_array_equal(frames, [[[SAT, 4090.0, 100.0]]])  # input untouched


def test_bad_dark_frames_are_named() -> None:
    frames = np.zeros((2, 4, 4, 3), dtype=np.uint16)
    with pytest.raises(InputError, match=r"dark: shape \(3, 4, 4, 3\) does not match"):
        subtract_dark(frames, np.zeros((3, 4, 4, 3)), black_level=BLACK, saturation=SAT)
    with pytest.raises(InputError, match="dark: contains NaN"):
        subtract_dark(frames, np.full((2, 4, 4, 3), np.nan), black_level=BLACK, saturation=SAT)
    with pytest.raises(InputError, match="saturation: must exceed black_level"):
        subtract_dark(frames, np.zeros((2, 4, 4, 3)), black_level=BLACK, saturation=10.0)
