"""The orthonormal 2-D Haar transform (the "non-standard" decomposition of Ng, Ramamoorthi & Hanrahan 2003).

An ``S x S`` image (``S`` a power of two) is transformed level by level: each 2 x 2 block
``a b / c d`` (``a`` top-left, ``b`` top-right, ``c`` bottom-left, ``d`` bottom-right) of the current
``s x s`` scaling image becomes one scaling coefficient and three details,

    scaling = (a + b + c + d) / 2        horizontal = (a - b + c - d) / 2
    vertical = (a + b - c - d) / 2       diagonal = (a - b - c + d) / 2,

stored in the Mallat layout: block ``(i, j)``'s scaling at ``[i, j]`` of the top-left ``s/2 x s/2``
(transformed again at the next level), its horizontal detail at ``[i, s/2 + j]``, vertical at
``[s/2 + i, j]``, diagonal at ``[s/2 + i, s/2 + j]``. After ``log2 S`` levels ``[0, 0]`` holds the image
sum over ``S``. The transform is orthonormal, so dot products are kept: ``sum(a * b) ==
sum(haar2(a) * haar2(b))``, which is what lets a relit pixel be summed in the wavelet domain. The GPU's
lighting pass (``resources/shaders/haar_level.frag``) computes the same layout.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError

FloatArray = NDArray[np.float64]


def haar_size(height: int, width: int) -> int:
    """The smallest power of two ``S`` with ``S >= height`` and ``S >= width``: the transform's domain."""
    side = max(int(height), int(width), 1)
    return 1 << (side - 1).bit_length()


def _check(a: NDArray[np.floating], axes: tuple[int, int]) -> int:
    s = a.shape[axes[0]]
    if s != a.shape[axes[1]] or s < 1 or s & (s - 1):
        raise InputError(f"Haar transform: the image must be S x S with S a power of two, got {a.shape}")
    return int(s)


def haar2(image: ArrayLike, *, axes: tuple[int, int] = (-2, -1)) -> FloatArray:
    """Forward transform of the ``S x S`` images along ``axes`` (rows, cols) of ``image``, float64.

    Leading and trailing axes are batched: ``(P, S, S)`` and ``(S, S, 3)`` both work (give ``axes``).
    """
    out = np.moveaxis(np.array(image, dtype=np.float64), axes, (-2, -1)).copy()
    s = _check(out, (-2, -1))
    while s > 1:
        block = out[..., :s, :s]
        a, b = block[..., 0::2, 0::2], block[..., 0::2, 1::2]
        c, d = block[..., 1::2, 0::2], block[..., 1::2, 1::2]
        h = s // 2
        level = np.empty_like(block)
        level[..., :h, :h] = (a + b + c + d) / 2
        level[..., :h, h:] = (a - b + c - d) / 2
        level[..., h:, :h] = (a + b - c - d) / 2
        level[..., h:, h:] = (a - b - c + d) / 2
        out[..., :s, :s] = level
        s = h
    return np.moveaxis(out, (-2, -1), axes)


def inverse_haar2(coefficients: ArrayLike, *, axes: tuple[int, int] = (-2, -1)) -> FloatArray:
    """Inverse of ``haar2`` (same layout and batching)."""
    out = np.moveaxis(np.array(coefficients, dtype=np.float64), axes, (-2, -1)).copy()
    size = _check(out, (-2, -1))
    s = 2
    while s <= size:
        h = s // 2
        sc, hz = out[..., :h, :h].copy(), out[..., :h, h:s].copy()
        vt, dg = out[..., h:s, :h].copy(), out[..., h:s, h:s].copy()
        out[..., 0:s:2, 0:s:2] = (sc + hz + vt + dg) / 2
        out[..., 0:s:2, 1:s:2] = (sc - hz + vt - dg) / 2
        out[..., 1:s:2, 0:s:2] = (sc + hz - vt - dg) / 2
        out[..., 1:s:2, 1:s:2] = (sc - hz - vt + dg) / 2
        s *= 2
    return np.moveaxis(out, (-2, -1), axes)


def level_of(index: ArrayLike, size: int) -> NDArray[np.int64]:
    """The level of each flat coefficient index (``row * size + col``): 0 for ``[0, 0]`` and the three
    details of the 1 x 1 level, ``k`` for the details of the ``2^k x 2^k`` level (finer: larger)."""
    flat = np.asarray(index, dtype=np.int64)
    row, col = np.divmod(flat, int(size))
    top = np.maximum(row, col)
    return np.where(top == 0, 0, np.floor(np.log2(np.maximum(top, 1))).astype(np.int64))
