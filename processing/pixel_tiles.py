"""The Haar transform over the scan's pixels, done a tile at a time (what ``preview_compress`` streams).

The orthonormal 2-D Haar transform of ``haar.haar2`` over the ``Q x Q`` pixel domain combines aligned
``2 x 2`` blocks, then aligned ``4 x 4`` ones, and so on: its first ``log2 B`` levels never look beyond an
aligned ``B x B`` tile. So a tile's own transform (``haar2`` over ``B x B``) already holds that tile's
final detail coefficients, only at other places: ``tile_positions`` maps them into the ``Q x Q`` Mallat
layout. Each tile's scaling coefficient (its local ``[0, 0]``) is one pixel of a ``G x G`` coarse image,
``G = Q / B``, whose own ``haar2`` is the top-left ``G x G`` block of the whole transform. A field of
40 000 pixels of 65 000 coefficients (31 GB as float32) is thus transformed holding one tile and the
coarse image (``(B * B + G * G) * S^2 * 3`` floats; 400 MB for B = G = 16 and S = 256).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .errors import InputError

#: The smallest tile side, and the largest coarse image side: ``tile_side`` balances the two.
TILE_MIN, GRID_MAX = 16, 16


def tile_side(pixel_size: int) -> int:
    """``B`` for the ``Q x Q`` pixel domain: at least ``TILE_MIN`` (or ``Q``), and ``Q / B`` at most
    ``GRID_MAX``."""
    q = int(pixel_size)
    if q < 1 or q & (q - 1):
        raise InputError(f"pixel domain: its side must be a power of two, got {q}")
    return min(q, max(TILE_MIN, q // GRID_MAX))


def tile_positions(tile: int, grid: int, tile_row: int, tile_col: int) -> NDArray[np.int64]:
    """Flat indices ``row * Q + col`` (``Q = tile * grid``) in the whole transform's Mallat layout of the
    ``tile * tile`` coefficients of tile ``(tile_row, tile_col)``'s own transform, flat in its layout.

    Entry 0 (the tile's scaling coefficient) is -1: it goes to the coarse image at
    ``(tile_row, tile_col)`` instead. A local detail at level half-size ``h`` (``h <= i, j < 2h`` in
    the quadrant it belongs to) sits, along each axis, at ``t * h + u`` if ``u < h`` and at
    ``grid * h + t * h + (u - h)`` otherwise.
    """
    if not (0 <= tile_row < grid and 0 <= tile_col < grid):
        raise InputError(f"tile ({tile_row}, {tile_col}) is outside the {grid} x {grid} grid")
    i, j = np.divmod(np.arange(tile * tile, dtype=np.int64), tile)
    top = np.maximum(np.maximum(i, j), 1)
    h = np.left_shift(1, np.floor(np.log2(top)).astype(np.int64))

    def axis(u: NDArray[np.int64], t: int) -> NDArray[np.int64]:
        return np.where(u < h, t * h + u, grid * h + t * h + (u - h))

    flat = axis(i, tile_row) * (tile * grid) + axis(j, tile_col)
    flat[0] = -1
    return flat
