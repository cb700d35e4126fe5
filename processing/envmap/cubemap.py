"""Cube maps laid out as a horizontal (4 x 3 faces) or vertical (3 x 4 faces) cross.

Each face of edge ``N`` pixels is the view, from the sphere centre, through a square window; a face pixel
at face coordinates ``(s, t)`` in [-1, 1] (``s`` to the image's right, ``t`` up) sees the direction
``F + s R + t U`` (normalised), with ``F`` the face's axis, ``R`` its image-right and ``U`` its image-up
direction, and ``R x U = -F``: each face is what a viewer inside sees, not mirrored.

Horizontal cross ``cube`` (width 4N, height 3N; blocks as (block row, block column))::

            [ +z ]
    [ +x ] [ -y ] [ -x ] [ +y ]
            [ -z ]

======  =====  ======  =====  =====
block   face   F       R      U
======  =====  ======  =====  =====
(1, 0)  +x     +x      -y     +z
(1, 1)  -y     -y      -x     +z
(1, 2)  -x     -x      +y     +z
(1, 3)  +y     +y      +x     +z
(0, 1)  +z     +z      -x     +y
(2, 1)  -z     -z      -x     -y
======  =====  ======  =====  =====

The middle row runs like the lat-long map (turning right: +x, -y, -x, +y), with its centre, -y, the
angular map's forward face, under +z and over -z. Vertical cross ``cube-vertical`` (width 3N, height 4N)::

            [ +z ]
    [ +x ] [ -y ] [ -x ]
            [ -z ]
            [ +y ]

with the same five faces and ``+y`` at block (3, 1) turned upside down (R = -x, U = -z) so that its top
edge meets the bottom of ``-z``, as a cross folds into a cube. Pixels off the faces are black and invalid.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError

FloatArray = NDArray[np.float64]

CUBE = "cube"
CUBE_VERTICAL = "cube-vertical"

_X, _Y, _Z = np.eye(3)

#: (name, block row, block column, F, R, U) for the faces of the horizontal cross.
_HORIZONTAL = (
    ("+x", 1, 0, _X, -_Y, _Z),
    ("-y", 1, 1, -_Y, -_X, _Z),
    ("-x", 1, 2, -_X, _Y, _Z),
    ("+y", 1, 3, _Y, _X, _Z),
    ("+z", 0, 1, _Z, -_X, _Y),
    ("-z", 2, 1, -_Z, -_X, -_Y),
)
_VERTICAL = (
    ("+x", 1, 0, _X, -_Y, _Z),
    ("-y", 1, 1, -_Y, -_X, _Z),
    ("-x", 1, 2, -_X, _Y, _Z),
    ("+y", 3, 1, _Y, -_X, -_Z),
    ("+z", 0, 1, _Z, -_X, _Y),
    ("-z", 2, 1, -_Z, -_X, -_Y),
)


def _faces(layout: str) -> tuple[tuple[str, int, int, FloatArray, FloatArray, FloatArray], ...]:
    if layout == CUBE:
        return _HORIZONTAL
    if layout == CUBE_VERTICAL:
        return _VERTICAL
    raise InputError(f"not a cube layout: {layout!r}")


def cross_shape(layout: str, face: int) -> tuple[int, int]:
    """``(height, width)`` of a cross with faces of ``face`` pixels."""
    _faces(layout)
    return (3 * face, 4 * face) if layout == CUBE else (4 * face, 3 * face)


def face_size(layout: str, shape: tuple[int, int]) -> int:
    """Face edge in pixels of a cross of ``shape``, or 0 if the shape is not such a cross."""
    h, w = shape
    n = w // 4 if layout == CUBE else w // 3
    return n if n > 0 and cross_shape(layout, n) == (h, w) else 0


def direction_to_pixel(layout: str, shape: tuple[int, int], d: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Unit directions ``(..., 3)`` -> continuous ``(rows, cols)`` on the face they pass through."""
    n = face_size(layout, shape)
    rows = np.full(d.shape[:-1], np.nan)
    cols = np.full(d.shape[:-1], np.nan)
    # The face is the one whose axis has the largest dot product; ties (edges) go to the first.
    axes = np.stack([f[3] for f in _faces(layout)])
    chosen = np.argmax(d @ axes.T, axis=-1)
    for k, (_, br, bc, f, r, u) in enumerate(_faces(layout)):
        sel = chosen == k
        dk = d[sel]
        depth = dk @ f
        s = np.clip((dk @ r) / depth, -1.0, 1.0)
        t = np.clip((dk @ u) / depth, -1.0, 1.0)
        # Keep exact edges inside their own face block.
        cols[sel] = bc * n + np.minimum((s + 1.0) * n / 2.0, np.nextafter(n, 0))
        rows[sel] = br * n + np.minimum((1.0 - t) * n / 2.0, np.nextafter(n, 0))
    return rows, cols


def _face_coords(
    layout: str, shape: tuple[int, int], rows: FloatArray, cols: FloatArray
) -> tuple[NDArray[np.int64], FloatArray, FloatArray]:
    """Face index (-1 off the faces) and face coordinates ``(s, t)`` of continuous pixel coordinates."""
    n = face_size(layout, shape)
    h, w = shape
    # Points on the image's outer edge belong to the block inside it.
    br = np.floor(np.where(rows == h, h - 0.5, rows) / n)
    bc = np.floor(np.where(cols == w, w - 0.5, cols) / n)
    index = np.full(rows.shape, -1, dtype=np.int64)
    for k, (_, fr, fc, *_rest) in enumerate(_faces(layout)):
        index[(br == fr) & (bc == fc)] = k
    s = 2.0 * (cols - bc * n) / n - 1.0
    t = 1.0 - 2.0 * (rows - br * n) / n
    return index, s, t


def pixel_to_direction(layout: str, shape: tuple[int, int], rows: FloatArray, cols: FloatArray) -> FloatArray:
    """Continuous ``(rows, cols)`` -> unit directions ``(..., 3)``; NaN off the faces."""
    index, s, t = _face_coords(layout, shape, rows, cols)
    d = np.full((*rows.shape, 3), np.nan)
    for k, (_, _, _, f, r, u) in enumerate(_faces(layout)):
        sel = index == k
        v = f + s[sel, None] * r + t[sel, None] * u
        d[sel] = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return d


def solid_angle_density(
    layout: str, shape: tuple[int, int], rows: FloatArray, cols: FloatArray
) -> FloatArray:
    """Steradians per unit pixel area: ``(2/N)^2 / (1 + s^2 + t^2)^(3/2)`` on a face, 0 off the faces."""
    n = face_size(layout, shape)
    index, s, t = _face_coords(layout, shape, rows, cols)
    dens = (2.0 / n) ** 2 / (1.0 + s * s + t * t) ** 1.5
    return np.where(index >= 0, dens, 0.0)


def _face_pixel_solid_angles(n: int) -> FloatArray:
    """Exact solid angle of each pixel of one face, shape ``(N, N)``.

    The solid angle of the window ``[0, s] x [0, t]`` on a face at unit distance is
    ``atan(s t / sqrt(1 + s^2 + t^2))``; a pixel is the signed sum over its four corners.
    """
    e = np.linspace(-1.0, 1.0, n + 1)
    s, t = np.meshgrid(e, e, indexing="ij")
    corner = np.arctan2(s * t, np.sqrt(1.0 + s * s + t * t))
    return np.asarray(corner[1:, 1:] - corner[:-1, 1:] - corner[1:, :-1] + corner[:-1, :-1])


def solid_angle_map(layout: str, shape: tuple[int, int]) -> FloatArray:
    """Exact steradians of each pixel of the cross, shape ``(H, W)``, 0 off the faces; sums to ``4 pi``."""
    n = face_size(layout, shape)
    out = np.zeros(shape)
    face = _face_pixel_solid_angles(n)  # symmetric in s and t, and in sign: one table serves every face
    for _, br, bc, *_rest in _faces(layout):
        out[br * n : (br + 1) * n, bc * n : (bc + 1) * n] = face
    return out
