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
Haar pass (``resources/shaders/haar_level.frag``) computes the same layout.
"""

from __future__ import annotations

from typing import Any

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


def _axes(ndim: int, axes: tuple[int, int]) -> tuple[int, int]:
    first, second = (a % ndim for a in axes)
    if first == second:
        raise InputError(f"Haar transform: axes must be two different axes, got {axes}")
    return first, second


def haar2(
    image: ArrayLike, *, axes: tuple[int, int] = (-2, -1), dtype: type[np.floating[Any]] = np.float64
) -> NDArray[np.floating[Any]]:
    """Forward transform of the ``S x S`` images along ``axes`` (rows, cols) of ``image``.

    Leading and trailing axes are batched: ``(P, S, S)`` and ``(S, S, 3)`` both work (give ``axes``).
    The result is a new array of ``dtype`` (float64 by default; float32 halves the time and memory of a
    large batch, with a relative error near 1e-7) in the input's axis order.
    """
    out = np.array(image, dtype=dtype)
    if out.ndim < 2:
        raise InputError(f"Haar transform: the image must be S x S with S a power of two, got {out.shape}")
    ax = _axes(out.ndim, axes)
    s = _check(out, ax)

    def view(rows: slice, cols: slice) -> NDArray[np.floating[Any]]:
        index: list[slice] = [slice(None)] * out.ndim
        index[ax[0]], index[ax[1]] = rows, cols
        return out[tuple(index)]

    while s > 1:
        h = s // 2
        a, b = view(slice(0, s, 2), slice(0, s, 2)), view(slice(0, s, 2), slice(1, s, 2))
        c, d = view(slice(1, s, 2), slice(0, s, 2)), view(slice(1, s, 2), slice(1, s, 2))
        top, top_diff = (a + b) * 0.5, (a - b) * 0.5  # new arrays: the block is free to overwrite
        bottom, bottom_diff = (c + d) * 0.5, (c - d) * 0.5
        view(slice(0, h), slice(0, h))[...] = top + bottom
        view(slice(0, h), slice(h, s))[...] = top_diff + bottom_diff
        view(slice(h, s), slice(0, h))[...] = top - bottom
        view(slice(h, s), slice(h, s))[...] = top_diff - bottom_diff
        s = h
    return out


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
