"""The orthonormal 2-D Haar transform: exact values, inverse, dot products, layout, batching, levels."""

from __future__ import annotations

import numpy as np
import pytest

from dualstage.processing.errors import InputError
from dualstage.processing.haar import haar2, haar_size, inverse_haar2, level_of


def test_a_two_by_two_block_gives_its_scaling_and_three_details() -> None:
    a, b, c, d = 1.0, 2.0, 3.0, 5.0
    out = haar2([[a, b], [c, d]])
    expected = [[(a + b + c + d) / 2, (a - b + c - d) / 2], [(a + b - c - d) / 2, (a - b - c + d) / 2]]
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-15)


def test_the_top_left_coefficient_is_the_sum_over_s_and_a_constant_has_no_details() -> None:
    image = np.full((16, 16), 2.5)
    out = haar2(image)
    assert out[0, 0] == pytest.approx(image.sum() / 16)
    out[0, 0] = 0
    assert np.abs(out).max() < 1e-13


def test_inverse_round_trip_and_dot_products_are_kept() -> None:
    rng = np.random.default_rng(5)
    x, y = rng.normal(size=(2, 32, 32))
    hx, hy = haar2(x), haar2(y)
    np.testing.assert_allclose(inverse_haar2(hx), x, rtol=0, atol=1e-13)
    # Orthonormal: the relit pixel can be summed in the wavelet domain.
    assert float((hx * hy).sum()) == pytest.approx(float((x * y).sum()), rel=1e-12)
    assert float((hx * hx).sum()) == pytest.approx(float((x * x).sum()), rel=1e-12)


def test_a_texel_spot_touches_one_coefficient_a_level_in_each_detail_band() -> None:
    # A delta at (5, 9) of a 16 x 16 image: the scaling plus 3 details at each of 4 levels, 13 in all.
    image = np.zeros((16, 16))
    image[5, 9] = 1.0
    out = haar2(image)
    assert np.count_nonzero(np.abs(out) > 1e-15) == 13
    # level 3 (8 x 8 blocks of details): block (5 // 2, 9 // 2) = (2, 4) at offset 8
    assert abs(out[2, 8 + 4]) == pytest.approx(0.5)
    assert abs(out[8 + 2, 4]) == pytest.approx(0.5)
    assert abs(out[8 + 2, 8 + 4]) == pytest.approx(0.5)


def test_batched_axes_and_float32_agree_with_one_image_at_a_time() -> None:
    rng = np.random.default_rng(6)
    batch = rng.normal(size=(4, 8, 8, 3))
    out = haar2(batch, axes=(1, 2))
    assert out.shape == batch.shape and out.flags.c_contiguous
    for p in range(4):
        for c in range(3):
            np.testing.assert_allclose(out[p, :, :, c], haar2(batch[p, :, :, c]), rtol=0, atol=1e-14)
    np.testing.assert_allclose(inverse_haar2(out, axes=(1, 2)), batch, rtol=0, atol=1e-13)
    single = haar2(batch, axes=(1, 2), dtype=np.float32)
    assert single.dtype == np.float32
    np.testing.assert_allclose(single, out, rtol=0, atol=1e-5)
    assert not np.shares_memory(haar2(batch, axes=(1, 2)), batch)  # the input is not changed


def test_levels_and_domain_size() -> None:
    size = 16
    flat = np.array([0, 1, size, size + 1, 2, 3 * size + 3, 4, 15 * size + 15])
    assert level_of(flat, size).tolist() == [0, 0, 0, 0, 1, 1, 2, 3]
    assert haar_size(112, 112) == 128 and haar_size(100, 130) == 256 and haar_size(1, 1) == 1


def test_bad_shapes_are_refused() -> None:
    with pytest.raises(InputError, match="S x S with S a power of two"):
        haar2(np.zeros((6, 6)))
    with pytest.raises(InputError, match="S x S with S a power of two"):
        haar2(np.zeros((4, 8)))
    with pytest.raises(InputError, match="two different axes"):
        haar2(np.zeros((4, 4)), axes=(0, -2))
