"""Environment-map layouts: image pixels <-> world directions, per-pixel solid angles, valid pixels.

An environment map is an array of shape ``(H, W, 3)``: linear RGB radiance arriving from world direction
``d`` (lights at infinity), row 0 at the top. Continuous pixel coordinates put the centre of pixel
``(i, j)`` at ``(row, col) = (i + 0.5, j + 0.5)``. The conventions are those of ``docs/environment-maps.md``
and the design's "Frames and conventions"; every layout is seen from inside unmirrored.

- ``latlong`` (W = 2H): ``col = W atan2(d_x, d_y) / (2 pi) mod W``, ``row = H acos(d_z) / pi``; the
  seam (col 0) faces +y, col W/4 faces +x, the centre -y; row 0 is the zenith.
- ``angular`` (Debevec light probe, W = H): forward -y at the centre, right -x, up +z; radius in the unit
  disk is the angle from forward over pi; the rim is +y.
- ``mirrorball`` (W = H): a chrome ball seen by an orthographic camera looking along -y (image right -x,
  up +z); the centre reflects +y, the rim -y.
- ``cube`` / ``cube-vertical``: cube faces in a horizontal (4 x 3 faces) or vertical (3 x 4) cross,
  see :mod:`.cubemap`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from . import cubemap

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

LATLONG = "latlong"
ANGULAR = "angular"
MIRRORBALL = "mirrorball"
CUBE = cubemap.CUBE
CUBE_VERTICAL = cubemap.CUBE_VERTICAL

#: Every layout name the functions here accept.
LAYOUTS = (LATLONG, ANGULAR, MIRRORBALL, CUBE, CUBE_VERTICAL)


def check_layout(layout: str) -> str:
    """Return ``layout`` if it is a known layout name, else raise :class:`InputError` listing them."""
    if layout not in LAYOUTS:
        raise InputError(f"unknown environment-map layout {layout!r}; expected one of {', '.join(LAYOUTS)}")
    return layout


def layout_shape(layout: str, size: int) -> tuple[int, int]:
    """``(height, width)`` of a ``layout`` image of resolution ``size``.

    ``size`` is the height for ``latlong`` (width ``2 size``), the diameter for ``angular`` and
    ``mirrorball`` and the face edge for the cube crosses (``3 size`` x ``4 size`` or
    ``4 size`` x ``3 size``).
    """
    check_layout(layout)
    if isinstance(size, bool) or not isinstance(size, int | np.integer) or size < 1:
        raise InputError(f"environment-map size must be a positive integer, got {size!r}")
    n = int(size)
    if layout == LATLONG:
        return n, 2 * n
    if layout in (ANGULAR, MIRRORBALL):
        return n, n
    return cubemap.cross_shape(layout, n)


def layout_size(layout: str, shape: tuple[int, ...]) -> int:
    """The ``size`` of :func:`layout_shape` for an image of ``shape``; raises if the shape does not fit."""
    check_layout(layout)
    h, w = int(shape[0]), int(shape[1])
    if layout == LATLONG:
        size, ok = h, w == 2 * h
        need = "width = 2 x height"
    elif layout in (ANGULAR, MIRRORBALL):
        size, ok = h, w == h
        need = "a square image"
    else:
        size = cubemap.face_size(layout, (h, w))
        ok = size > 0
        need = "4:3 (width:height) faces of equal size" if layout == CUBE else "3:4 faces of equal size"
    if not ok or size < 1:
        raise InputError(f"the {layout} layout needs {need}; got {w} x {h} pixels (width x height)")
    return size


def infer_layout(shape: tuple[int, ...]) -> str:
    """The layout an image of ``shape`` must have: 2:1 lat-long, 4:3 or 3:4 cube cross.

    Square images are either an angular map or a mirror ball: that cannot be told from the shape, so this
    raises :class:`InputError` asking for the layout.
    """
    h, w = int(shape[0]), int(shape[1])
    if w == 2 * h:
        return LATLONG
    if 3 * w == 4 * h and h % 3 == 0:
        return CUBE
    if 4 * w == 3 * h and w % 3 == 0:
        return CUBE_VERTICAL
    if w == h:
        raise InputError(
            f"a square {w} x {h} map may be an angular map or a mirror ball: "
            "say which (--from angular|mirrorball)"
        )
    raise InputError(
        f"cannot tell the layout of a {w} x {h} map (width x height): "
        "lat-long is 2:1, a cube cross 4:3 or 3:4"
    )


def _unit(directions: ArrayLike) -> FloatArray:
    d = np.asarray(directions, dtype=np.float64)
    if d.shape[-1:] != (3,):
        raise InputError(f"directions must have shape (..., 3), got {d.shape}")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(d / np.linalg.norm(d, axis=-1, keepdims=True))


def direction_to_pixel(
    layout: str, shape: tuple[int, ...], directions: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Directions ``(..., 3)`` (need not be unit) -> continuous pixel coordinates ``(rows, cols)``.

    ``shape`` is the image's ``(height, width, ...)``. Every direction lands on a valid pixel.
    """
    check_layout(layout)
    h, w = int(shape[0]), int(shape[1])
    d = _unit(directions)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    if layout == LATLONG:
        u = np.mod(np.arctan2(x, y) / (2.0 * math.pi), 1.0)
        v = np.arccos(np.clip(z, -1.0, 1.0)) / math.pi
        return v * h, np.minimum(u * w, np.nextafter(w, 0))
    if layout == ANGULAR:
        # forward f = -y, right = -x, up = +z
        theta = np.arccos(np.clip(-y, -1.0, 1.0))
        side = np.hypot(x, z)
        safe = side > 1e-300
        scale = np.where(safe, theta / math.pi / np.where(safe, side, 1.0), 0.0)
        a = np.where(safe, -x * scale, np.where(theta > 1.0, 1.0, 0.0))  # the backward pole: a rim point
        b = z * scale
        return (1.0 - b) * h / 2.0, (a + 1.0) * w / 2.0
    if layout == MIRRORBALL:
        # The normal that reflects the viewing ray (0, 1, 0)-bound light r is the half vector of r and +y.
        half = np.stack([x, y + 1.0, z], axis=-1)
        norm = np.linalg.norm(half, axis=-1)
        back = norm < 1e-12  # r = -y: the whole rim; take its rightmost point
        n = half / np.where(back, 1.0, norm)[..., None]
        a = np.where(back, 1.0, -n[..., 0])
        b = np.where(back, 0.0, n[..., 2])
        return (1.0 - b) * h / 2.0, (a + 1.0) * w / 2.0
    return cubemap.direction_to_pixel(layout, (h, w), d)


def pixel_to_direction(layout: str, shape: tuple[int, ...], rows: ArrayLike, cols: ArrayLike) -> FloatArray:
    """Continuous pixel coordinates -> unit directions, shape ``rows.shape + (3,)``; NaN off the map.

    Off the map means outside the unit disk (angular, mirror ball), outside the cross's faces (cube) or
    outside the image.
    """
    check_layout(layout)
    h, w = int(shape[0]), int(shape[1])
    r = np.asarray(rows, dtype=np.float64)
    c = np.asarray(cols, dtype=np.float64)
    if layout == LATLONG:
        phi = 2.0 * math.pi * c / w
        theta = math.pi * r / h
        d = np.stack([np.sin(theta) * np.sin(phi), np.sin(theta) * np.cos(phi), np.cos(theta)], axis=-1)
        d[(r < 0) | (r > h) | (c < 0) | (c > w)] = np.nan
        return d
    if layout in (ANGULAR, MIRRORBALL):
        a = 2.0 * c / w - 1.0
        b = 1.0 - 2.0 * r / h
        rho2 = a * a + b * b
        outside = rho2 > 1.0
        if layout == ANGULAR:
            rho = np.sqrt(rho2)
            theta = math.pi * rho
            scale = np.where(rho > 1e-300, np.sin(theta) / np.where(rho > 1e-300, rho, 1.0), math.pi)
            d = np.stack([-a * scale, -np.cos(theta), b * scale], axis=-1)
        else:
            ny = np.sqrt(np.clip(1.0 - rho2, 0.0, None))
            n = np.stack([-a, ny, b], axis=-1)
            d = 2.0 * ny[..., None] * n
            d[..., 1] -= 1.0
        d[outside] = np.nan
        return d
    return cubemap.pixel_to_direction(layout, (h, w), r, c)


def solid_angle_density(layout: str, shape: tuple[int, ...], rows: ArrayLike, cols: ArrayLike) -> FloatArray:
    """Steradians per unit pixel area (one pixel = 1 x 1) at continuous pixel coordinates; 0 off the map."""
    check_layout(layout)
    h, w = int(shape[0]), int(shape[1])
    r = np.asarray(rows, dtype=np.float64)
    c = np.asarray(cols, dtype=np.float64)
    if layout == LATLONG:
        # dOmega = sin(theta) dtheta dphi with theta = pi row / H, phi = 2 pi col / W
        inside = (r >= 0) & (r <= h) & (c >= 0) & (c <= w)
        return np.where(inside, np.sin(math.pi * r / h) * (2.0 * math.pi**2 / (w * h)), 0.0)
    if layout in (ANGULAR, MIRRORBALL):
        a = 2.0 * c / w - 1.0
        b = 1.0 - 2.0 * r / h
        rho = np.hypot(a, b)
        pixel_area = 4.0 / (w * h)  # in the unit-disk coordinates (a, b)
        if layout == ANGULAR:
            # rho = theta / pi: dOmega = sin(theta) dtheta dpsi = pi sin(pi rho) / rho  da db
            safe = rho > 1e-12
            dens = np.where(safe, math.pi * np.sin(math.pi * rho) / np.where(safe, rho, 1.0), math.pi**2)
        else:
            # rho = sin(alpha), r at 2 alpha from +y: dOmega = 2 sin(2 alpha) dalpha dpsi = 4 da db
            dens = np.full_like(rho, 4.0)
        return np.where(rho <= 1.0, dens * pixel_area, 0.0)
    return cubemap.solid_angle_density(layout, (h, w), r, c)


def solid_angle_map(layout: str, shape: tuple[int, ...], *, supersample: int = 8) -> FloatArray:
    """Steradians each pixel covers, shape ``(H, W)``; sums to ``4 pi`` (exact for lat-long and cubes).

    The disk layouts integrate the density over ``supersample`` x ``supersample`` points per pixel so
    rim pixels get only their part inside the disk.
    """
    check_layout(layout)
    h, w = int(shape[0]), int(shape[1])
    layout_size(layout, (h, w))
    if layout == LATLONG:
        theta = math.pi * np.arange(h + 1) / h
        band = np.cos(theta[:-1]) - np.cos(theta[1:])
        return np.repeat((band * (2.0 * math.pi / w))[:, None], w, axis=1)
    if layout in (CUBE, CUBE_VERTICAL):
        return cubemap.solid_angle_map(layout, (h, w))
    if supersample < 1:
        raise InputError(f"supersample must be at least 1, got {supersample}")
    offsets = (np.arange(supersample) + 0.5) / supersample
    rows0, cols0 = np.meshgrid(np.arange(h, dtype=np.float64), np.arange(w, dtype=np.float64), indexing="ij")
    total = np.zeros((h, w))
    for dr in offsets:
        for dc in offsets:
            total += solid_angle_density(layout, (h, w), rows0 + dr, cols0 + dc)
    return total / supersample**2


def pixel_centres(shape: tuple[int, ...]) -> tuple[FloatArray, FloatArray]:
    """Continuous coordinates of every pixel centre, two arrays of shape ``(H, W)``."""
    rows, cols = np.meshgrid(np.arange(shape[0]) + 0.5, np.arange(shape[1]) + 0.5, indexing="ij")
    return rows, cols


def direction_map(layout: str, shape: tuple[int, ...]) -> FloatArray:
    """Unit direction of every pixel centre, shape ``(H, W, 3)``; NaN off the map."""
    return pixel_to_direction(layout, shape, *pixel_centres(shape))


def valid_mask(layout: str, shape: tuple[int, ...]) -> BoolArray:
    """Pixels whose centre is on the map (inside the disk, on a cube face), shape ``(H, W)``."""
    d = direction_map(layout, shape)
    return np.asarray(np.all(np.isfinite(d), axis=-1))
