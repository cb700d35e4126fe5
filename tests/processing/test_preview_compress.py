"""Compressing a field into the preview transport: exactness without a budget, the selection rules against
brute force, streaming by blocks, quantisation, and bad input."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import zarr

from dualstage.processing.errors import InputError
from dualstage.processing.haar import haar2, level_of
from dualstage.processing.preview_compress import (
    FLOAT16_MAX,
    LEVEL_WEIGHT,
    PRUNE_AT,
    TransportCompressor,
    compress_transport,
    field_blocks,
)
from dualstage.processing.preview_transport import lighting_image, relight_transport

SIZE = 16


def _texels() -> np.ndarray:
    """The pixels of a disc inside the 16 x 16 domain, row-major (as ``field/texels``)."""
    rows, cols = np.mgrid[:SIZE, :SIZE]
    inside = (rows - 7.3) ** 2 + (cols - 7.6) ** 2 < 7.5**2
    return np.argwhere(inside).astype(np.int32)


def _field(rows: int = 3, cols: int = 4, seed: int = 1) -> np.ndarray:
    """Lobes of different widths plus a little noise, 1/sr, float16 as a processed field."""
    texels = _texels()
    rng = np.random.default_rng(seed)
    out = np.zeros((rows, cols, len(texels), 3))
    for i in range(rows):
        for j in range(cols):
            centre = rng.uniform(3, 12, size=2)
            width = rng.uniform(0.7, 4.0)
            lobe = np.exp(-((texels - centre) ** 2).sum(axis=1) / (2 * width**2)) / width**2
            out[i, j] = lobe[:, None] * rng.uniform(0.2, 1.0, size=3) + rng.normal(0, 1e-3, (len(texels), 3))
    return out.astype(np.float16)


def _coefficients(field: np.ndarray) -> np.ndarray:
    """Dense Haar coefficients (P, S^2, 3), float64: the brute-force reference."""
    texels = _texels()
    r, c, n, _ = field.shape
    image = np.zeros((r * c, SIZE, SIZE, 3))
    image[:, texels[:, 0], texels[:, 1]] = field.reshape(r * c, n, 3)
    return haar2(image, axes=(1, 2)).reshape(r * c, SIZE * SIZE, 3)


def _lighting(seed: int = 2) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0, 2, size=(len(_texels()), 3))


def _block_sums(images: np.ndarray) -> np.ndarray:
    """``<|R|, |psi_k|>`` for every coefficient ``k`` of non-negative images (P, S, S, 3), in the Mallat
    layout: a detail's ``|psi|`` is its block's scaling function, so all four outputs of a block are the
    block's scaling coefficient of ``|R|``."""
    out = images.copy()
    s = out.shape[1]
    while s > 1:
        h = s // 2
        block = out[:, :s, :s]
        total = (block[:, ::2, ::2] + block[:, ::2, 1::2] + block[:, 1::2, ::2] + block[:, 1::2, 1::2]) / 2
        for rows in (slice(0, h), slice(h, s)):
            for cols in (slice(0, h), slice(h, s)):
                out[:, rows, cols] = total
        s = h
    return out


@pytest.mark.parametrize("dtype", ["float32", "float16"])
def test_without_a_budget_the_relight_is_exact_to_rounding(dtype) -> None:
    field, texels, light = _field(), _texels(), _lighting()
    transport = compress_transport(field, texels, SIZE, budget=None, dtype=dtype, across_pixels=False)
    assert transport.values.dtype == np.dtype(dtype)
    relit = relight_transport(transport, light, texels)
    exact = np.einsum("rcnk,nk->rck", field.astype(np.float64), light)
    # The relit pixel is sum_k v_k l_k with v_k the stored c_k. The float32 transform makes each c_k
    # within 2 roundings a level (2 log2 S u32 in all, u32 = 2^-24) of its block's absolute sum
    # A_k = <|R|, |psi_k|>; float16 then rounds it by up to u16 |c_k|, u16 = 2^-11. So
    # |relit - exact| <= sum_k (2 (log2 S + 1) u32 A_k + u16 |c_k|) |l_k| (float32: u16 = 0).
    coefficients = _coefficients(field)
    r, c, n, _ = field.shape
    magnitude = np.zeros((r * c, SIZE, SIZE, 3))
    magnitude[:, texels[:, 0], texels[:, 1]] = np.abs(field.astype(np.float64).reshape(r * c, n, 3))
    sums = _block_sums(magnitude).reshape(r * c, SIZE * SIZE, 3)
    lit = np.abs(haar2(lighting_image(light, texels, SIZE), axes=(0, 1)).reshape(-1, 3))
    u16 = 2.0**-11 if dtype == "float16" else 0.0
    gamma = 2 * (np.log2(SIZE) + 1) * 2.0**-24
    bound = np.einsum("pkc,kc->pc", gamma * sums + u16 * np.abs(coefficients), lit).reshape(exact.shape)
    error = np.abs(relit - exact)
    assert np.all(error <= bound)
    if dtype == "float16":  # the rounding did happen: float32's bound alone does not hold
        assert np.any(error > np.einsum("pkc,kc->pc", gamma * sums, lit).reshape(exact.shape))


def _rank(coefficients: np.ndarray, level_weight: float = LEVEL_WEIGHT) -> np.ndarray:
    """What the rules rank each coefficient ``(P, S * S, 3)`` by: ``|c|^2 2^(-w level)``."""
    return (coefficients**2).sum(axis=2) * 2.0 ** (-level_weight * level_of(np.arange(SIZE * SIZE), SIZE))


@pytest.mark.parametrize("level_weight", [0.0, LEVEL_WEIGHT])
def test_the_global_rule_keeps_the_largest_coefficients_of_the_field_up_to_each_pixels_cap(
    level_weight,
) -> None:
    field, texels = _field(), _texels()
    budget, cap = 8, 45
    compressor = TransportCompressor(
        3, 4, texels, SIZE, budget=budget, max_terms=cap, across_pixels=False, level_weight=level_weight
    )
    pooled = []
    for i in range(3):  # one pixel at a time: the candidate pool (PRUNE_AT T at most) is pruned
        for j in range(4):
            compressor.add(field[i : i + 1, j : j + 1], i, j)
            pooled.append(compressor._selections[0].pooled)
    # the memory bound: never more than PRUNE_AT T candidates kept, and pruning ran
    assert max(pooled) <= PRUNE_AT * budget * 12 and any(b < a for a, b in itertools.pairwise(pooled))
    transport = compressor.finish()
    assert transport.terms == budget * 12
    key = _rank(_coefficients(field), level_weight)
    capped = key.copy()
    for p in range(12):  # a pixel's coefficients beyond its cap largest are out of the running
        capped[p, np.argsort(-key[p])[cap:]] = -1
    threshold = np.sort(capped.ravel())[-budget * 12]
    expected = {(p, k) for p, k in zip(*np.nonzero(capped >= threshold), strict=True)}
    pixel = np.repeat(np.arange(12), np.diff(transport.offsets))
    got = set(zip(pixel.tolist(), transport.index.tolist(), strict=True))
    assert got == expected
    counts = np.diff(transport.offsets)
    assert counts.max() <= cap and counts.min() < budget < counts.max()  # variable counts
    # Values are the coefficients (float32); within a pixel, first ranked first.
    np.testing.assert_allclose(
        transport.values, _coefficients(field)[pixel, transport.index.astype(np.int64)], rtol=1e-5, atol=1e-8
    )
    for p in range(12):
        part = slice(transport.offsets[p], transport.offsets[p + 1])
        assert np.all(np.diff(key[p, transport.index[part].astype(np.int64)]) <= 0)


def test_the_level_weight_gives_the_coarse_levels_more_of_the_budget() -> None:
    field, texels = _field(), _texels()
    levels = {
        w: level_of(compress_transport(field, texels, SIZE, budget=8, level_weight=w).index, SIZE).mean()
        for w in (0.0, LEVEL_WEIGHT, 4.0)
    }
    assert levels[0.0] > levels[LEVEL_WEIGHT] > levels[4.0]


def test_count_relative_and_coarse_rules() -> None:
    field, texels = _field(), _texels()
    key = _rank(_coefficients(field))
    count = compress_transport(field, texels, SIZE, budget=10, selection="count", across_pixels=False)
    assert np.diff(count.offsets).tolist() == [10] * 12
    first = count.index[: count.offsets[1]].astype(np.int64)
    assert set(first.tolist()) == set(np.argsort(-key[0])[:10].tolist())

    relative = compress_transport(field, texels, SIZE, budget=10, selection="relative", across_pixels=False)
    share = key / key.sum(axis=1, keepdims=True)
    pixel = np.repeat(np.arange(12), np.diff(relative.offsets))
    kept = share[pixel, relative.index.astype(np.int64)]
    assert relative.terms == 120 and kept.min() >= np.sort(share.ravel())[-120]

    coarse = compress_transport(field, texels, SIZE, budget=20, coarse=4, across_pixels=False)
    block = {r * SIZE + c for r in range(4) for c in range(4)}
    for p in range(12):
        terms = coarse.index[coarse.offsets[p] : coarse.offsets[p + 1]].tolist()
        assert block <= set(terms) and set(terms[:16]) == block  # forced terms first


def test_a_chunked_zarr_field_gives_the_same_transport_as_the_array(tmp_path) -> None:
    field, texels = _field(5, 3), _texels()
    stored = zarr.create_array(
        tmp_path / "f.zarr", shape=field.shape, chunks=(2, 2, *field.shape[2:]), dtype=field.dtype
    )
    stored[...] = field
    a = compress_transport(stored, texels, SIZE, budget=12)
    b = compress_transport(field, texels, SIZE, budget=12)
    np.testing.assert_array_equal(a.offsets, b.offsets)
    np.testing.assert_array_equal(a.index, b.index)
    np.testing.assert_array_equal(a.values, b.values)
    assert list(field_blocks(field.shape, (2, 2))) == [
        (0, 0, 2, 2),
        (0, 2, 2, 1),
        (2, 0, 2, 2),
        (2, 2, 2, 1),
        (4, 0, 1, 2),
        (4, 2, 1, 1),
    ]


def test_float16_values_beyond_its_range_are_kept_as_float32() -> None:
    field, texels = _field(1, 2).astype(np.float32), _texels()
    assert compress_transport(field, texels, SIZE, budget=30, dtype="float16").values.dtype == np.float16
    field[0, 1, 10] = 4 * FLOAT16_MAX  # a tiny, very bright spot
    transport = compress_transport(field, texels, SIZE, budget=30, dtype="float16")
    assert transport.values.dtype == np.float32
    assert np.abs(transport.values).max() > FLOAT16_MAX


def test_bad_input_is_refused() -> None:
    field, texels = _field(1, 2), _texels()
    with pytest.raises(InputError, match="selection: expected one of global, count, relative"):
        compress_transport(field, texels, SIZE, selection="largest")
    with pytest.raises(InputError, match="dtype: expected one of float32, float16"):
        compress_transport(field, texels, SIZE, dtype="float64")
    with pytest.raises(InputError, match="level_weight: expected a number >= 0, got -1"):
        compress_transport(field, texels, SIZE, level_weight=-1)
    with pytest.raises(InputError, match="budget: expected a positive number"):
        compress_transport(field, texels, SIZE, budget=0)
    with pytest.raises(InputError, match="coarse: its 64 terms a pixel do not fit a budget of 20"):
        compress_transport(field, texels, SIZE, budget=20, coarse=8)
    with pytest.raises(InputError, match="a power of two"):
        compress_transport(field, texels, 12, budget=20)
    with pytest.raises(InputError, match="inside the 8 x 8 domain"):
        compress_transport(field, texels, 8, budget=20)
    with pytest.raises(InputError, match=r"expected shape \(R, C, N, 3\)"):
        compress_transport(field[0], texels, SIZE)
    compressor = TransportCompressor(1, 2, texels, SIZE, budget=5)
    compressor.add(field[:, :1], 0, 0)
    with pytest.raises(InputError, match="were added before"):
        compressor.add(field[:, :1], 0, 0)
    with pytest.raises(InputError, match="outside the 1 x 2 scan"):
        compressor.add(field, 0, 1)
    with pytest.raises(InputError, match="1 of 2 scan pixels were never added"):
        compressor.finish()
    bad = field.astype(np.float32)
    bad[0, 0, 0, 0] = np.nan
    with pytest.raises(InputError, match="reflectance must be finite"):
        compress_transport(bad, texels, SIZE)
