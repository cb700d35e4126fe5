"""The transport transformed across the scan's pixels too (``across_pixels``, the default): the tile-wise
transform against the whole one, exactness without a budget, the global rule against brute force over the
dense 4-D coefficients, and independence from the order the field's blocks arrive in."""

from __future__ import annotations

import numpy as np
import pytest

from dualstage.processing.errors import InputError
from dualstage.processing.haar import haar2, haar_size
from dualstage.processing.pixel_tiles import tile_positions, tile_side
from dualstage.processing.preview_compress import LEVEL_WEIGHT, TransportCompressor, compress_transport
from dualstage.processing.preview_transport import PreviewTransport, relight_transport

from .test_preview_compress import SIZE, _coefficients, _field, _lighting, _rank, _texels

U32 = 2.0**-24


@pytest.mark.parametrize(("tile", "grid"), [(4, 4), (2, 8), (8, 1), (1, 4), (16, 2)])
def test_tiles_and_their_coarse_image_are_the_whole_transform(tile, grid) -> None:
    q = tile * grid
    image = np.random.default_rng(tile + grid).normal(size=(q, q, 3))
    out, coarse = np.full((q * q, 3), np.nan), np.zeros((grid, grid, 3))
    for ti in range(grid):
        for tj in range(grid):
            local = haar2(image[ti * tile : (ti + 1) * tile, tj * tile : (tj + 1) * tile], axes=(0, 1))
            where = tile_positions(tile, grid, ti, tj)
            assert where[0] == -1
            out[where[1:]] = local.reshape(tile * tile, 3)[1:]
            coarse[ti, tj] = local[0, 0]
    top = (np.arange(grid)[:, None] * q + np.arange(grid)[None, :]).ravel()
    out[top] = haar2(coarse, axes=(0, 1)).reshape(-1, 3)
    np.testing.assert_array_equal(out, haar2(image, axes=(0, 1)).reshape(-1, 3))  # same sums, same order


def test_tile_side_balances_tile_and_coarse_image() -> None:
    assert [tile_side(q) for q in (1, 4, 16, 32, 256, 512, 1024)] == [1, 4, 16, 16, 16, 32, 64]
    with pytest.raises(InputError, match="power of two, got 12"):
        tile_side(12)
    with pytest.raises(InputError, match=r"tile \(2, 0\) is outside the 2 x 2 grid"):
        tile_positions(4, 2, 2, 0)


def _dense(field: np.ndarray) -> np.ndarray:
    """The dense 4-D coefficients (Q * Q, S * S, 3), float64: pixel-domain Haar of the per-pixel ones."""
    rows, cols = field.shape[:2]
    q = haar_size(rows, cols)
    grid = np.zeros((q, q, SIZE * SIZE, 3))
    grid[:rows, :cols] = _coefficients(field).reshape(rows, cols, SIZE * SIZE, 3)
    return haar2(grid, axes=(0, 1)).reshape(q * q, SIZE * SIZE, 3)


def test_without_a_budget_the_relight_is_exact_to_rounding() -> None:
    # 20 x 24 pixels: Q = 32, two by two tiles of 16 and their coarse image.
    field, texels, light = _field(20, 24), _texels(), _lighting()
    transport = compress_transport(field, texels, SIZE, budget=None, across_pixels=True)
    assert transport.pixel_size == 32 and transport.row_count == 1024
    relit = relight_transport(transport, light, texels)
    wide = field.astype(np.float64)
    exact = np.einsum("rcnk,nk->rck", wide, light)
    # Each float32 coefficient is within 2 roundings a level, over log2 S + log2 Q levels, of its 4-D
    # block's absolute sum; a pixel is rebuilt from 3 details a pixel-domain level and one scaling, each
    # weighted 1 / side of its block, and a block's absolute sum is at most side x the largest pixel's
    # sum_n |R| |L|. So |relit - exact| <= (3 log2 Q + 1) gamma max_p sum_n |R_p| |L|.
    gamma = 2 * (np.log2(SIZE) + np.log2(32) + 2) * U32
    largest = np.einsum("rcnk,nk->rck", np.abs(wide), np.abs(light)).max()
    error = np.abs(relit - exact)
    assert error.max() <= (3 * 5 + 1) * gamma * largest
    assert error.max() > 0  # float32 did round (the bound is not vacuous)


@pytest.mark.parametrize("level_weight", [0.0, LEVEL_WEIGHT])
def test_the_global_rule_keeps_the_largest_4d_coefficients(level_weight) -> None:
    field, texels = _field(20, 24), _texels()
    budget = 6
    transport = compress_transport(
        field, texels, SIZE, budget=budget, across_pixels=True, level_weight=level_weight
    )
    total = budget * 20 * 24
    assert transport.terms == total
    dense = _dense(field)
    key = _rank(dense, level_weight)
    threshold = np.sort(key.ravel())[-total]
    expected = set(zip(*np.nonzero(key >= threshold), strict=True))
    row = np.repeat(np.arange(transport.row_count), np.diff(transport.offsets))
    assert set(zip(row.tolist(), transport.index.tolist(), strict=True)) == expected
    np.testing.assert_allclose(
        transport.values, dense[row, transport.index.astype(np.int64)], rtol=1e-5, atol=1e-7
    )
    counts = np.diff(transport.offsets)
    assert counts.max() > 4 * budget  # coarse rows hold many terms: no per-row cap across pixels


def test_blocks_in_any_order_give_the_same_transport() -> None:
    field, texels = _field(20, 24), _texels()
    reference = compress_transport(field, texels, SIZE, budget=10, across_pixels=True)
    compressor = TransportCompressor(20, 24, texels, SIZE, budget=10, across_pixels=True)
    blocks = [(r, c) for r in range(0, 20, 5) for c in range(0, 24, 6)]
    for k in np.random.default_rng(3).permutation(len(blocks)):
        r, c = blocks[k]
        compressor.add(field[r : r + 5, c : c + 6], r, c)
    again = compressor.finish()
    for name in ("offsets", "index", "values"):
        np.testing.assert_array_equal(getattr(again, name), getattr(reference, name))


@pytest.mark.parametrize(("rows", "cols"), [(1, 1), (1, 3), (5, 2)])
def test_small_and_thin_scans(rows, cols) -> None:
    field, texels, light = _field(rows, cols), _texels(), _lighting()
    transport = compress_transport(field, texels, SIZE, budget=None, across_pixels=True)
    assert transport.pixel_size == haar_size(rows, cols)
    exact = np.einsum("rcnk,nk->rck", field.astype(np.float64), light)
    np.testing.assert_allclose(relight_transport(transport, light, texels), exact, rtol=1e-5, atol=1e-6)


def _gliding_field(rows: int, cols: int) -> np.ndarray:
    """One lobe whose centre glides a tenth of a texel from pixel to pixel: neighbours see alike."""
    texels = _texels().astype(np.float64)
    out = np.zeros((rows, cols, len(texels), 3))
    for i in range(rows):
        for j in range(cols):
            centre = np.array([5.0 + 0.1 * i, 5.0 + 0.1 * j])
            lobe = np.exp(-((texels - centre) ** 2).sum(axis=1) / (2 * 1.5**2))
            out[i, j] = lobe[:, None] * (0.5, 0.3, 0.2)
    return out


def test_by_default_the_scheme_that_keeps_more_energy_is_chosen() -> None:
    texels = _texels()
    for field, across in ((_gliding_field(16, 16), True), (_field(16, 16), False)):
        compressor = TransportCompressor(16, 16, texels, SIZE, budget=8)
        compressor.add(field, 0, 0)
        transport = compressor.finish()
        energy = compressor.kept_energy
        assert (transport.pixel_size == 16) is across
        assert (energy["across pixels"] > energy["per pixel"]) is across
        forced = compress_transport(field, texels, SIZE, budget=8, across_pixels=across)
        np.testing.assert_array_equal(transport.index, forced.index)
        np.testing.assert_array_equal(transport.values, forced.values)


def test_a_pixel_size_that_does_not_cover_the_scan_is_refused() -> None:
    with pytest.raises(InputError, match="pixel_size must be the power of two covering the 5 x 3 scan"):
        PreviewTransport(5, 3, 4, np.zeros(17, np.int64), np.zeros(0, np.uint32), np.zeros((0, 3)), 4)
