"""A solid-angle-weighted mip pyramid over an environment map, and trilinear look-up weights into it.

Level 0 is the image's pixel grid; each coarser level sums 2 x 2 blocks of the one below (a missing row or
column at an odd edge counts as empty). The pyramid is kept as one flat array of *nodes*, every level's
pixels one after another, so a look-up is a sparse row of weights over nodes. A look-up at a point reads
``(L * Omega)`` and ``Omega`` (radiance x sr, sr) with the same bilinear weights and returns their ratio:
the solid-angle-weighted mean radiance around the point. Off-map pixels (``Omega = 0``: outside a disk, off
the cube faces) drop out of every average by themselves, and a block's value is its energy over its solid
angle, as a filter on the sphere should be.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class PyramidLayout:
    """Shapes of the levels and where each starts in the flat node array.

    Levels halve (rounding up) until one side is 1 pixel.
    """

    shapes: tuple[tuple[int, int], ...]
    offsets: tuple[int, ...]
    size: int

    @classmethod
    def for_shape(cls, shape: tuple[int, int]) -> PyramidLayout:
        """The pyramid over an image of ``(height, width)``."""
        shapes = [(int(shape[0]), int(shape[1]))]
        while min(shapes[-1]) > 1:
            h, w = shapes[-1]
            shapes.append(((h + 1) // 2, (w + 1) // 2))
        offsets = [0]
        for h, w in shapes:
            offsets.append(offsets[-1] + h * w)
        return cls(shapes=tuple(shapes), offsets=tuple(offsets[:-1]), size=offsets[-1])


def reduce(pyramid: PyramidLayout, values: FloatArray) -> FloatArray:
    """Block sums of ``values`` ``(H, W)`` or ``(H, W, C)`` at all levels, flat: ``(nodes[, C])``."""
    cur = np.asarray(values, dtype=np.float64)
    parts = [cur.reshape((-1, *cur.shape[2:]))]
    for h, w in pyramid.shapes[1:]:
        padded = np.zeros((2 * h, 2 * w, *cur.shape[2:]))
        padded[: cur.shape[0], : cur.shape[1]] = cur
        cur = padded[0::2, 0::2] + padded[1::2, 0::2] + padded[0::2, 1::2] + padded[1::2, 1::2]
        parts.append(cur.reshape((-1, *cur.shape[2:])))
    return np.concatenate(parts, axis=0)


def expand(pyramid: PyramidLayout, nodes: FloatArray) -> FloatArray:
    """Transpose of :func:`reduce` for one channel: each level-0 pixel gets the sum over the nodes above it.

    ``nodes`` shape ``(nodes,)``; returns ``(H, W)``.
    """
    # Coarse to fine: each level adds its own nodes to the sum of the levels above, doubled in both
    # directions (and cropped at an odd edge). That is about 4/3 of one level-0 image of work, where adding
    # every level up-sampled to full size would be one image per level.
    total: FloatArray | None = None
    for (h, w), start in zip(reversed(pyramid.shapes), reversed(pyramid.offsets), strict=True):
        level = nodes[start : start + h * w].reshape(h, w)
        if total is None:
            total = level.astype(np.float64, copy=True)
            continue
        above_h, above_w = total.shape
        doubled = np.empty((2 * above_h, 2 * above_w))
        doubled.reshape(above_h, 2, above_w, 2)[...] = total[:, None, :, None]
        total = doubled[:h, :w] + level
    assert total is not None  # a pyramid has at least its level 0
    return total


def bilinear_taps(
    shape: tuple[int, int], rows: FloatArray, cols: FloatArray, *, wrap_columns: bool
) -> tuple[IntArray, FloatArray]:
    """Flat pixel indices ``(n, 4)`` and bilinear weights ``(n, 4)`` at continuous ``(rows, cols)``.

    Coordinates are in this level's pixels (centres at +0.5). Rows clamp at the edges; columns wrap when
    ``wrap_columns`` (lat-long) and clamp otherwise.
    """
    h, w = shape
    y = rows - 0.5
    x = cols - 0.5
    y0 = np.floor(y)
    x0 = np.floor(x)
    fy = y - y0
    fx = x - x0
    r0 = np.clip(y0, 0, h - 1).astype(np.int64)
    r1 = np.clip(y0 + 1, 0, h - 1).astype(np.int64)
    if wrap_columns:
        c0 = np.mod(x0, w).astype(np.int64)
        c1 = np.mod(x0 + 1, w).astype(np.int64)
    else:
        c0 = np.clip(x0, 0, w - 1).astype(np.int64)
        c1 = np.clip(x0 + 1, 0, w - 1).astype(np.int64)
    index = np.stack([r0 * w + c0, r0 * w + c1, r1 * w + c0, r1 * w + c1], axis=-1)
    weight = np.stack([(1 - fy) * (1 - fx), (1 - fy) * fx, fy * (1 - fx), fy * fx], axis=-1)
    return index, weight


def trilinear_weights(
    pyramid: PyramidLayout,
    omega_nodes: FloatArray,
    rows: FloatArray,
    cols: FloatArray,
    level: FloatArray,
    *,
    wrap_columns: bool,
) -> tuple[IntArray, IntArray, FloatArray, NDArray[np.bool_]]:
    """Sparse look-up rows: ``value_s = sum over entries of weight * energy[node]``.

    Parameters
    ----------
    pyramid : PyramidLayout
    omega_nodes : ndarray, shape (nodes,)
        ``reduce(pyramid, solid_angles)``: steradians per node.
    rows, cols : ndarray, shape (n,)
        Level-0 continuous pixel coordinates of the look-ups.
    level : ndarray, shape (n,)
        Fractional mip level of each look-up, clipped to the pyramid.
    wrap_columns : bool
        Whether columns wrap (lat-long).

    Returns
    -------
    sample, node : ndarray of int, shape (m,)
        Which look-up and which node each entry belongs to (up to 8 entries per look-up).
    weight : ndarray, shape (m,)
        Entry weights, per steradian: applied to ``reduce(L * Omega)`` they give mean radiance.
    usable : ndarray of bool, shape (n,)
        Look-ups whose taps touch at least one on-map pixel; the weights of a usable look-up applied to
        ``omega_nodes`` sum to exactly 1.
    """
    n = rows.size
    top = len(pyramid.shapes) - 1
    lam = np.clip(level, 0.0, float(top))
    k0 = np.minimum(np.floor(lam).astype(np.int64), top)
    frac = lam - k0
    samples, nodes, weights, level_w, omegas = [], [], [], [], []
    for k, (shape, start) in enumerate(zip(pyramid.shapes, pyramid.offsets, strict=True)):
        lower = k0 == k
        upper = (k0 + 1 == k) & (frac > 0)
        sel = np.nonzero(lower | upper)[0]
        if sel.size == 0:
            continue
        scale = 0.5**k
        index, weight = bilinear_taps(shape, rows[sel] * scale, cols[sel] * scale, wrap_columns=wrap_columns)
        index = index + start
        omega = np.einsum("ij,ij->i", weight, omega_nodes[index])
        samples.append(sel)
        nodes.append(index)
        weights.append(weight)
        level_w.append(np.where(omega > 0, np.where(lower[sel], 1.0 - frac[sel], frac[sel]), 0.0))
        omegas.append(omega)
    # A level whose taps all fall off the map is left out and the other renormalised.
    used = np.zeros(n)
    for sel, lw in zip(samples, level_w, strict=True):
        used[sel] += lw
    usable = used > 0
    out_s, out_n, out_w = [], [], []
    for sel, index, weight, lw, omega in zip(samples, nodes, weights, level_w, omegas, strict=True):
        keep = lw > 0
        factor = lw[keep] / (omega[keep] * used[sel[keep]])
        out_s.append(np.repeat(sel[keep], 4))
        out_n.append(index[keep].reshape(-1))
        out_w.append((weight[keep] * factor[:, None]).reshape(-1))
    if not out_s:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros(0), usable
    return np.concatenate(out_s), np.concatenate(out_n), np.concatenate(out_w), usable
