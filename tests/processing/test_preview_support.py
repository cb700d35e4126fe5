"""The support bits and the gate (processing/preview_support): a pixel none of whose support is lit is black,
and the gate never darkens a pixel the exact relight lights."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dualstage.processing.errors import InputError
from dualstage.processing.preview_compress import compress_transport
from dualstage.processing.preview_support import (
    GATE_CELLS,
    SUPPORT_BITS,
    cell_side,
    cells_across,
    gate,
    lit_cells,
    support_bits,
    support_words,
    texel_cells,
)
from dualstage.processing.preview_transport import relight_transport


def domain(size):
    """Every texel of the ``size x size`` domain, row-major, as (N, 2)."""
    return np.stack(np.divmod(np.arange(size * size), size), axis=-1)


def test_cells_are_two_texels_at_256_and_fewer_for_a_large_scan() -> None:
    pixels = 200 * 200
    assert (cell_side(256, pixels), cells_across(256, pixels), support_words(256, pixels)) == (2, 128, 512)
    assert (cell_side(512, pixels), cells_across(512, pixels)) == (4, 128)
    assert (cell_side(64, pixels), cells_across(64, pixels), support_words(64, pixels)) == (1, 64, 128)
    assert (cell_side(4, 1), support_words(4, 1)) == (1, 1)  # 16 cells in one word
    # the whole scan's bits stay within SUPPORT_BITS (128 MiB)
    assert cells_across(256, 400 * 400) == 64 and cells_across(256, 1000 * 1000) == 32
    for scan in (1, pixels, 400 * 400, 1000 * 1000, 4000 * 4000):
        assert cells_across(512, scan) ** 2 * scan <= SUPPORT_BITS or cells_across(512, scan) == 1
    np.testing.assert_array_equal(
        texel_cells([[0, 0], [1, 1], [2, 5], [255, 255]], 256, pixels), [0, 0, 130, 16383]
    )


def test_a_bit_is_set_exactly_where_a_cell_holds_a_non_zero_texel() -> None:
    rng = np.random.default_rng(3)
    size = 32
    texels = domain(size)
    cells = texel_cells(texels, size, 5)
    field = np.where(rng.random((5, size * size, 1)) < 0.01, rng.random((5, size * size, 3)), 0.0)
    field[2, 7, 1] = -1e-30  # any channel, any sign
    field[4] = 0.0
    bits = support_bits(field, cells, support_words(size, 5))
    assert bits.dtype == np.uint32 and bits.shape == (5, support_words(size, 5))
    unpacked = (bits[:, :, None] >> np.arange(32, dtype=np.uint32)) & 1
    expected = np.zeros((5, size * size), dtype=bool)
    for p in range(5):
        expected[p, cells[(field[p] != 0).any(axis=1)]] = True
    np.testing.assert_array_equal(unpacked.reshape(5, -1).astype(bool), expected)
    assert expected[2, cells[7]] and not bits[4].any()


def test_the_gate_never_changes_the_exact_relight_and_blacks_what_no_light_reaches() -> None:
    rng = np.random.default_rng(7)
    size, rows, cols = 16, 6, 5
    texels = domain(size)
    n = texels.shape[0]
    cells = texel_cells(texels, size, rows * cols)
    # each pixel sees a random disc of the domain; the light is a few lamps in the dark
    centre = rng.uniform(0, size, (rows * cols, 2))
    radius = rng.uniform(1, 6, rows * cols)
    inside = np.linalg.norm(texels[None] - centre[:, None], axis=-1) < radius[:, None]
    field = np.where(inside[..., None], rng.uniform(0.1, 1.0, (rows * cols, n, 3)), 0.0)
    lighting = np.zeros((n, 3))
    lighting[rng.choice(n, 6, replace=False)] = rng.uniform(0.5, 2.0, (6, 3))
    exact = np.einsum("pnk,nk->pk", field, lighting).reshape(rows, cols, 3)
    support = support_bits(field, cells, support_words(size, rows * cols))
    lit = lit_cells(lighting, cells)
    assert 0 < lit.size <= 6
    np.testing.assert_array_equal(gate(exact, support, lit), exact)
    assert (exact.sum(axis=-1) == 0).sum() >= 5  # pixels that see none of the lamps (this seed: 12 of 30)
    # A truncated transport across pixels leaks its neighbours' light onto those pixels; gated, they are
    # black again, and the lit ones are as before.
    transport = compress_transport(
        field.reshape(rows, cols, n, 3), texels, size, budget=24, across_pixels=True
    )
    assert transport.pixel_size == 8 and transport.support is not None
    np.testing.assert_array_equal(transport.support, support)
    assert transport.nonnegative  # so the relit image is clamped at zero
    gated = relight_transport(transport, lighting, texels)
    unclamped = dataclasses.replace(transport, support=None, nonnegative=False)
    ungated = relight_transport(unclamped, lighting, texels)
    dark = exact.sum(axis=-1) == 0
    assert np.abs(ungated[dark]).max() > 1e-3 * exact.max()  # the residue the gate removes
    assert ungated.min() < 0 and gated.min() == 0
    assert not gated[dark].any()
    np.testing.assert_array_equal(gated[~dark], np.maximum(ungated[~dark], 0.0))
    assert np.linalg.norm(gated - exact) < np.linalg.norm(ungated - exact)


def test_the_gate_keeps_negatives_and_many_lit_cells_turn_it_off() -> None:
    image = np.array([[[1.0, -2.0, 3.0], [4.0, 5.0, 6.0]]])
    support = np.zeros((2, 1), dtype=np.uint32)
    support[0, 0] = 1 << 3  # pixel 0 sees cell 3 only; pixel 1 sees nothing
    np.testing.assert_array_equal(gate(image, support, np.array([3])), [[[1.0, -2.0, 3.0], [0, 0, 0]]])
    np.testing.assert_array_equal(gate(image, support, np.array([2])), np.zeros((1, 2, 3)))
    every = np.arange(GATE_CELLS + 1)
    wide = np.zeros((2, support_words(256, 2)), dtype=np.uint32)
    np.testing.assert_array_equal(gate(image, wide, every), image)
    with pytest.raises(InputError, match="support: expected 2 pixels"):
        gate(image, support[:1], np.array([3]))
    with pytest.raises(InputError, match=r"reflectance: expected shape \(b, 2, 3\)"):
        support_bits(np.zeros((1, 3, 3)), np.zeros(2, np.int64), 1)


def test_a_transport_refuses_support_bits_of_the_wrong_shape() -> None:
    field = np.zeros((2, 3, 16, 3))
    field[0, 1, 5] = 1.0
    transport = compress_transport(field, domain(4), 4, budget=None)
    assert transport.support.shape == (6, 1) and transport.support[1, 0] == 1 << 5
    assert transport.nonnegative
    field[1, 2, 3, 0] = -1e-6  # noise below zero: not clamped
    assert not compress_transport(field, domain(4), 4, budget=None).nonnegative
    with pytest.raises(InputError, match=r"support must be uint32 \(6, 1\)"):
        dataclasses.replace(transport, support=np.zeros((5, 1), np.uint32))
