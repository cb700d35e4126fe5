"""``haar.haar2`` in place, compiled: the preview's transforms without the reference's temporaries.

The reference (``haar.haar2``) copies its input and, at each level, makes four quarter-size temporaries
and four more for the sums it stores: at the 512 x 512 domain of a 384 px camera, and for a 16 x 16 tile
of such pixels (805 MB), that is most of the preview's time (62 % measured, a third of it in the first
copy). Here the array given is transformed where it is, one cache-sized slab of its trailing axes at a
time: the slab is gathered into a buffer, its levels computed in the buffer and a scratch of the same
size, and scattered back. Every value is the reference's arithmetic in its order and precision
(``(a + b) * 0.5`` and the rest, in the array's dtype, no fast-math), so the result is bit for bit
``haar2``'s (tested for float32 and float64, both axis layouts the preview uses).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .errors import InputError
from .haar import _axes, _check

#: Elements of the trailing axes a slab takes: with S = 512 and float32 a slab is S^2 * 8 * 4 = 8 MB per
#: buffer for one pixel's RGB image (3 elements), or a 16 x 16 tile's slab of 4096 elements, 4 MB.
SLAB_BYTES = 4 * 2**20


def haar2_inplace(array: NDArray[np.floating[Any]], *, axes: tuple[int, int]) -> NDArray[np.floating[Any]]:
    """Replace ``array``'s ``S x S`` images along ``axes`` by their ``haar.haar2`` transform; returns it.

    ``array`` must be C-contiguous, float32 or float64, with ``axes`` two adjacent axes (rows then
    columns): ``(P, S, S, 3)`` with ``axes=(1, 2)``, ``(B, B, K, 3)`` with ``axes=(0, 1)``.
    """
    if array.dtype not in (np.float32, np.float64) or not array.flags.c_contiguous:
        raise InputError(f"Haar transform in place: expected a C-contiguous float array, got {array.dtype}")
    first, second = _axes(array.ndim, axes)
    if second != first + 1:
        raise InputError(f"Haar transform in place: the axes must be adjacent, got {axes}")
    size = _check(array, (first, second))
    pre = int(np.prod(array.shape[:first], dtype=np.int64))
    post = int(np.prod(array.shape[second + 1 :], dtype=np.int64))
    if array.size:
        slab = max(1, min(post, SLAB_BYTES // (size * size * array.itemsize)))
        _levels(array.reshape(pre, size, size, post), slab, array.dtype.type(0.5))
    return array


@njit(nogil=True, cache=True)
def _levels(x: Any, slab: int, half: Any) -> None:
    """The transform of ``x`` ``(pre, S, S, post)`` over its axes 1 and 2, a slab of ``post`` at a time."""
    pre, size, _, post = x.shape
    buf = np.empty((size, size, slab), x.dtype)
    tmp = np.empty((size, size, slab), x.dtype)
    for p in range(pre):
        for start in range(0, post, slab):
            width = min(slab, post - start)
            for i in range(size):
                for j in range(size):
                    for k in range(width):
                        buf[i, j, k] = x[p, i, j, start + k]
            s = size
            while s > 1:
                h = s // 2
                for i in range(h):
                    for j in range(h):
                        for k in range(width):
                            a, b = buf[2 * i, 2 * j, k], buf[2 * i, 2 * j + 1, k]
                            c, d = buf[2 * i + 1, 2 * j, k], buf[2 * i + 1, 2 * j + 1, k]
                            top, top_diff = (a + b) * half, (a - b) * half
                            bottom, bottom_diff = (c + d) * half, (c - d) * half
                            tmp[i, j, k] = top + bottom
                            tmp[i, h + j, k] = top_diff + bottom_diff
                            tmp[h + i, j, k] = top - bottom
                            tmp[h + i, h + j, k] = top_diff - bottom_diff
                for i in range(s):
                    for j in range(s):
                        for k in range(width):
                            buf[i, j, k] = tmp[i, j, k]
                s = h
            for i in range(size):
                for j in range(size):
                    for k in range(width):
                        x[p, i, j, start + k] = buf[i, j, k]
