"""The compiled, in-place Haar transform and the compiled ranking key are bit for bit the reference's."""

from __future__ import annotations

import numpy as np
import pytest

from dualstage.processing.errors import InputError
from dualstage.processing.haar import haar2
from dualstage.processing.haar_fast import haar2_inplace
from dualstage.processing.preview_rank import weighted_energy


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize(
    ("shape", "axes"),
    [
        ((5, 16, 16, 3), (1, 2)),  # a batch of pixels' RGB images (the preview's fisheye transform)
        ((4, 4, 37, 3), (0, 1)),  # a tile of pixels (the transform across pixels)
        ((2, 8, 8), (1, 2)),
        ((1, 1, 3), (0, 1)),  # S = 1: nothing to do
    ],
)
def test_in_place_is_bit_for_bit_the_reference(shape, axes, dtype) -> None:
    rng = np.random.default_rng(3)
    # values over many magnitudes, so that a different rounding anywhere would show
    image = (rng.normal(size=shape) * rng.lognormal(sigma=4, size=shape)).astype(dtype)
    expected = haar2(image, axes=axes, dtype=dtype)
    got = haar2_inplace(image.copy(), axes=axes)
    assert got.dtype == dtype
    np.testing.assert_array_equal(got, expected)


def test_a_slab_smaller_than_the_trailing_axes_gives_the_same(monkeypatch) -> None:
    from dualstage.processing import haar_fast  # noqa: PLC0415

    image = np.random.default_rng(4).normal(size=(8, 8, 50, 3)).astype(np.float32)
    monkeypatch.setattr(haar_fast, "SLAB_BYTES", 8 * 8 * 4 * 7)  # slabs of 7 of the 150 elements
    np.testing.assert_array_equal(
        haar2_inplace(image.copy(), axes=(0, 1)), haar2(image, axes=(0, 1), dtype=np.float32)
    )


def test_bad_arrays_are_refused() -> None:
    with pytest.raises(InputError, match="C-contiguous float"):
        haar2_inplace(np.zeros((4, 4), np.int32), axes=(0, 1))
    with pytest.raises(InputError, match="C-contiguous float"):
        haar2_inplace(np.zeros((4, 4, 2), np.float32)[:, :, :1].reshape(4, 4, 1)[::1, ::-1], axes=(0, 1))
    with pytest.raises(InputError, match="adjacent"):
        haar2_inplace(np.zeros((4, 3, 4), np.float32), axes=(0, 2))
    with pytest.raises(InputError, match="power of two"):
        haar2_inplace(np.zeros((6, 6), np.float32), axes=(0, 1))


def test_the_ranking_key_is_the_einsum_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    coefficients = (rng.normal(size=(6, 4096, 3)) * rng.lognormal(sigma=4, size=(6, 4096, 1))).astype(
        np.float32
    )
    weight = (2.0 ** -rng.integers(0, 9, 4096)).astype(np.float32)
    expected = np.einsum("bkc,bkc->bk", coefficients, coefficients) * weight
    np.testing.assert_array_equal(weighted_energy(coefficients, weight), expected)
