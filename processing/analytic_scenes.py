"""Reflectance fields of analytic scenes, in the fisheye domain: truth for tests and the headless demo.

The scene is a ball of radius ``a`` (sphere radii) at the centre, seen by an orthographic virtual camera
looking along -x from the laser port's side (DESIGN.md "Virtual camera"): scan row 0 is at the top (+z) and
columns increase to the right, which looking along -x with +z up is +y. Rays that miss the ball go on to
light the wall, so their reflectance function is a spot of unit integral at the wall point they hit.

The wall is treated as distant (each reflectance function is indexed by direction from the sphere centre,
ignoring the parallax of points a fraction ``a`` off centre), which is also how a dual light stage's data are
relit. The ball does not shadow itself, so the diffuse and mirror fields are exact under that model.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from . import fisheye
from .errors import InputError
from .fisheye import FisheyeCalibration

Material = Literal["diffuse", "mirror"]


def ball_view(
    size: int, *, ball_radius: float, extent: float = 0.6
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Virtual-camera geometry of a ball: per scan pixel the wall hit point and the ball normal.

    Parameters
    ----------
    size : int
        The scan is ``size`` x ``size`` pixels covering ``[-extent, extent]`` sphere radii in y and z.
    ball_radius : float
        Ball radius in sphere radii, ``0 < ball_radius < extent``.

    Returns
    -------
    wall : ndarray, shape (size, size, 3)
        Unit direction of the wall point each ray meets when it misses the ball.
    normal : ndarray, shape (size, size, 3)
        Outward unit normal where the ray meets the ball (NaN where it misses).
    hits : ndarray of bool, shape (size, size)
        Whether the ray meets the ball.
    """
    # The scan's corners must still meet the sphere wall: extent * sqrt(2) < 1.
    if not 0 < ball_radius < extent < 1 / math.sqrt(2):
        raise InputError(
            "ball_radius and extent must satisfy 0 < ball_radius < extent < 0.707, "
            f"got {ball_radius}, {extent}"
        )
    coords = (np.arange(size) + 0.5) / size * 2 * extent - extent
    z = -coords[:, None] * np.ones((1, size))  # row 0 at the top (+z)
    y = coords[None, :] * np.ones((size, 1))  # columns to the right (+y looking along -x)
    wall = np.stack([-np.sqrt(1 - y**2 - z**2), y, z], axis=-1)
    rho2 = (y**2 + z**2) / ball_radius**2
    hits = rho2 < 1
    with np.errstate(invalid="ignore"):
        nx = np.sqrt(1 - rho2)
    normal = np.stack([nx, y / ball_radius, z / ball_radius], axis=-1)
    normal[~hits] = np.nan
    return wall, normal, hits


def _spot(
    calib: FisheyeCalibration, solid_angle: NDArray[np.float64], direction: NDArray[np.float64]
) -> NDArray[np.float64]:
    """A reflectance function of unit integral at ``direction``, spread bilinearly over four texels."""
    row, col = fisheye.direction_to_pixel(calib, direction)
    r0, c0 = math.floor(row - 0.5), math.floor(col - 0.5)
    fr, fc = row - 0.5 - r0, col - 0.5 - c0
    out = np.zeros((calib.height, calib.width))
    weights = {
        (r0, c0): (1 - fr) * (1 - fc),
        (r0, c0 + 1): (1 - fr) * fc,
        (r0 + 1, c0): fr * (1 - fc),
        (r0 + 1, c0 + 1): fr * fc,
    }
    kept = {
        k: w
        for k, w in weights.items()
        if 0 <= k[0] < calib.height and 0 <= k[1] < calib.width and solid_angle[k] > 0
    }
    norm = sum(kept.values())
    for (r, c), w in kept.items():
        out[r, c] = w / norm / solid_angle[r, c]
    return out


def ball_field(
    calib: FisheyeCalibration,
    *,
    size: int,
    material: Material,
    ball_radius: float = 0.45,
    albedo: tuple[float, float, float] = (0.8, 0.8, 0.8),
    extent: float = 0.6,
) -> NDArray[np.float32]:
    """The reflectance field of a diffuse or mirror ball, per steradian, shape ``(size * size, H * W, 3)``.

    Diffuse: ``R(n) = albedo / pi * max(0, N . n)``; mirror: a spot of integral ``albedo`` at the reflection
    of the view direction. Pixels are in row-major scan order; texels are the flattened fisheye image.
    """
    if material not in ("diffuse", "mirror"):
        raise InputError(f"material must be 'diffuse' or 'mirror', got {material!r}")
    albedo_a = np.asarray(albedo, dtype=np.float64)
    if albedo_a.shape != (3,) or np.any(albedo_a < 0) or np.any(albedo_a > 1):
        raise InputError(f"albedo must be three values in [0, 1], got {albedo!r}")
    wall, normal, hits = ball_view(size, ball_radius=ball_radius, extent=extent)
    solid_angle = fisheye.solid_angle_map(calib)
    dirs = np.nan_to_num(fisheye.direction_map(calib)).reshape(-1, 3)
    field = np.zeros((size * size, calib.height * calib.width, 3), dtype=np.float32)
    view = np.array([1.0, 0.0, 0.0])  # toward the virtual camera
    for p, (wall_p, normal_p, hit) in enumerate(
        zip(wall.reshape(-1, 3), normal.reshape(-1, 3), hits.reshape(-1), strict=True)
    ):
        if not hit:
            field[p] = _spot(calib, solid_angle, wall_p).reshape(-1, 1)
        elif material == "diffuse":
            cosine = np.clip(dirs @ normal_p, 0.0, None) * (solid_angle.reshape(-1) > 0)
            field[p] = cosine[:, None] * (albedo_a / math.pi)[None, :]
        else:
            reflected = 2 * np.dot(normal_p, view) * normal_p - view
            field[p] = _spot(calib, solid_angle, reflected).reshape(-1, 1) * albedo_a[None, :]
    return field
