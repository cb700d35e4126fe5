"""Each scan pixel's support over the fisheye, as bits: the preview's gate that keeps unlit pixels black.

A relit pixel ``sum_n R_p(n) L(n) dOmega_n`` is exactly zero when no lit texel (``L > 0``) lies where the
pixel's reflectance function is non-zero: a wall in the ball's shadow under a sun, the side of the ball
facing away from a lamp in a dark room. The compressed transport does not know that: truncating the
coefficients across pixels leaves every pixel a faint residue of its neighbours' light (about 1 % of the
image's mean pixel under a 2-degree sun on the benchmark's glossy ball: docs/preview.md). So the cache also
keeps, per scan pixel, one bit per fisheye cell (``SUPPORT_CELLS`` a side of the ``S x S`` domain; 2 x 2
texels at S = 256; fewer cells for a scan so large that the bits would pass ``SUPPORT_BITS``): set where any
of the cell's texels is non-zero in the pixel's reflectance function.

Per frame the lit cells are those holding a texel whose lighting is positive in any channel. A pixel none of
whose support cells is lit is black, exactly (the bits over-cover the support, never under-cover it). The
test costs one bit look-up per lit cell per pixel, so it is only made while at most ``GATE_CELLS`` cells are
lit (a sun, a few lamps); under a sky every cell is lit and the test would pass every pixel anyway.

The bits are exact, so the gate only fires where a pixel's function is exactly zero: the virtual stage's
noiseless fields, the texels the calibration does not measure. A captured field's noise is non-zero almost
everywhere, and there the gate passes every pixel (a support taken above the noise would be the next step:
docs/preview.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError

#: Cells a side of the ``S x S`` Haar domain (fewer when S is smaller): 2 x 2 texels at S = 256. At 4 x 4
#: texels the glossy ball's p95 under a 2-degree sun is 0.020-0.073, at 2 x 2 0.016-0.036 (docs/preview.md).
SUPPORT_CELLS = 128
#: Most bits of a whole scan (128 MiB): a 200 x 200 scan keeps 128 x 128 cells (82 MB), a 400 x 400 one
#: 64 x 64, a 1000 x 1000 one 32 x 32.
SUPPORT_BITS = 2**30
#: Most lit cells the gate tests a pixel against; beyond it every pixel passes.
GATE_CELLS = 256


def cells_across(size: int, pixels: int) -> int:
    """Support cells a side of the ``S x S`` domain (a power of two) for a scan of ``pixels``: at most
    ``SUPPORT_CELLS`` and ``S``, and fewer while the scan's bits would pass ``SUPPORT_BITS``."""
    cells = min(SUPPORT_CELLS, int(size))
    while cells > 1 and cells * cells * max(1, int(pixels)) > SUPPORT_BITS:
        cells //= 2
    return cells


def cell_side(size: int, pixels: int) -> int:
    """Texels a side of one support cell on the ``S x S`` domain."""
    return int(size) // cells_across(size, pixels)


def support_words(size: int, pixels: int) -> int:
    """uint32 words a pixel's bits take: ``ceil(cells_across(S, pixels)^2 / 32)``."""
    return -(-(cells_across(size, pixels) ** 2) // 32)


def texel_cells(texels: ArrayLike, size: int, pixels: int) -> NDArray[np.int64]:
    """Flat support cell ``(row // side) * cells + col // side`` of each texel; ``texels`` (N, 2) fisheye
    ``(row, col)`` inside the domain, of a scan of ``pixels``."""
    where = np.asarray(texels, dtype=np.int64)
    if where.ndim != 2 or where.shape[1] != 2:
        raise InputError(f"texels: expected shape (N, 2), got {where.shape}")
    side, across = cell_side(size, pixels), cells_across(size, pixels)
    return (where[:, 0] // side) * across + where[:, 1] // side


def support_bits(reflectance: ArrayLike, cells: NDArray[np.int64], words: int) -> NDArray[np.uint32]:
    """The bits of ``reflectance`` (b, N, 3) (b pixels' functions at the N texels whose cells are ``cells``,
    from ``texel_cells``): ``(b, words)`` uint32 (``support_words``), cell ``k`` at bit ``k % 32`` of word
    ``k // 32``."""
    data = np.asarray(reflectance)
    if data.ndim != 3 or data.shape[1:] != (cells.shape[0], 3):
        raise InputError(f"reflectance: expected shape (b, {cells.shape[0]}, 3), got {data.shape}")
    mask = np.zeros((data.shape[0], words * 32), dtype=bool)
    pixel, texel = np.nonzero((data != 0).any(axis=2))
    mask[pixel, cells[texel]] = True
    packed = np.packbits(mask, axis=1, bitorder="little")
    return packed.view("<u4").astype(np.uint32, copy=False)


def lit_cells(lighting: ArrayLike, cells: NDArray[np.int64]) -> NDArray[np.int64]:
    """The cells (sorted) holding a texel of ``lighting`` (N, 3) (radiance x sr at the texels whose cells
    are ``cells``) positive in any channel."""
    light = np.asarray(lighting)
    if light.shape != (cells.shape[0], 3):
        raise InputError(f"lighting: expected shape ({cells.shape[0]}, 3), got {light.shape}")
    return np.unique(cells[(light > 0).any(axis=1)])


def gate(image: ArrayLike, support: NDArray[np.uint32], lit: NDArray[np.int64]) -> NDArray[np.float64]:
    """``image`` (R, C, 3) with every pixel whose ``support`` (R * C, W) has no bit among the ``lit`` cells
    set to black; ungated while more than ``GATE_CELLS`` cells are lit."""
    out = np.array(image, dtype=np.float64)
    rows, cols = out.shape[:2]
    if support.shape[0] != rows * cols:
        raise InputError(f"support: expected {rows * cols} pixels' bits, got {support.shape[0]}")
    if lit.size > GATE_CELLS:
        return out
    bits = (support[:, lit // 32] >> (lit % 32).astype(np.uint32)) & 1
    on = bits.any(axis=1).reshape(rows, cols)
    return out * on[..., None]
