"""The fisheye's image circle from a frame of the evenly lit empty sphere (roll: ``fisheye_roll_fit``;
radial correction: ``fisheye_lens_fit``).

The camera at the top pole sees the whole sphere, so a frame of the evenly lit wall is a bright disc. Its
edge is not the image circle itself but the camera port's edge: the port is a black cap of half-angle
``alpha`` around the zenith, and the zenith is the whole rim, so the port is the annulus outside the ideal
radius ``s = sqrt(2) sin(pi/4 - alpha/4)`` (``g(s)`` with a radial correction). The disc's edge is a circle
concentric with the image circle; ``fit_image_circle`` finds it and scales it to the 90-degree radius.

Continuous pixel coordinates put the centre of pixel ``(i, j)`` at ``(row, col) = (i + 0.5, j + 0.5)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from . import fisheye
from .errors import InputError
from .fisheye import FisheyeCalibration

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class CircleFit:
    """The image circle found in a frame, continuous pixel coordinates (pixel centres at ``+0.5``).

    Attributes
    ----------
    cx, cy : float
        Centre, pixels (column, row).
    radius : float
        Image-circle radius ``R``, pixels: the image radius of the 90-degree camera ray.
    edge_radius : float
        Radius of the lit disc's edge (the camera port's edge), pixels; ``radius`` if there is no port.
    residual_rms_px : float
        Rms distance of the kept edge points from the fitted edge circle, pixels.
    points : ndarray, shape (K, 2)
        The kept edge points, (row, col).
    rejected : int
        Edge points rejected as occluded, frame-clipped or outliers.
    width, height : int
        The frame's size, pixels.
    """

    cx: float
    cy: float
    radius: float
    edge_radius: float
    residual_rms_px: float
    points: FloatArray
    rejected: int
    width: int
    height: int

    def calibration(self, *, roll: float = 0.0, radial: Sequence[float] = ()) -> FisheyeCalibration:
        """This circle as a ``FisheyeCalibration`` with ``roll`` (radians) and ``radial`` coefficients."""
        return FisheyeCalibration(
            width=self.width,
            height=self.height,
            cx=self.cx,
            cy=self.cy,
            radius=self.radius,
            roll=roll,
            radial=tuple(radial),
        )


def summed_channels(image: ArrayLike) -> FloatArray:
    """(H, W) or (H, W, 3) -> (H, W) float64, channels summed (their relative gains do not matter here)."""
    a = np.asarray(image, dtype=np.float64)
    if a.ndim == 3 and a.shape[2] in (1, 3):
        a = a.sum(axis=2)
    if a.ndim != 2 or min(a.shape) < 16:
        raise InputError(f"image must have shape (H, W) or (H, W, 3) with H, W >= 16, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError("image must be finite (black-subtracted linear values)")
    return a


def port_edge_scale(camera_port_half_angle: float, radial: Sequence[float] = ()) -> float:
    """Normalised image radius (rim = 1) where a zenith port of this half-angle (radians) begins."""
    if not 0.0 <= camera_port_half_angle < math.pi / 2:
        raise InputError(f"camera_port_half_angle must be in [0, pi/2) radians, got {camera_port_half_angle}")
    s = math.sqrt(2.0) * math.sin(math.pi / 4 - camera_port_half_angle / 4)
    return float(fisheye._radial_forward(np.array([s]), tuple(float(c) for c in radial))[0])


def _rough_disc(gray: FloatArray) -> tuple[float, float, float]:
    """Centroid and equal-area radius of the lit disc, holes filled: good to a pixel or two."""
    lit = gray > 0.1 * np.percentile(gray, 99)
    labels, count = ndimage.label(lit)
    if count == 0:
        raise InputError("image: no lit disc found (is it black-subtracted and of the lit sphere?)")
    largest = 1 + int(np.argmax(ndimage.sum_labels(lit, labels, np.arange(1, count + 1))))
    disc = ndimage.binary_fill_holes(labels == largest)
    rows, cols = np.nonzero(disc)
    return float(cols.mean() + 0.5), float(rows.mean() + 0.5), math.sqrt(rows.size / math.pi)


def _edge_points(
    gray: FloatArray, centre: tuple[float, float], r0: float, *, half_width: float, rays: int
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """The 50 % crossing of the edge along ``rays`` radial rays within ``r0 +- half_width`` pixels.

    Returns (K, 2) points (row, col) and which rays gave a clean single falling edge."""
    cx, cy = centre
    step = 0.1
    t = np.arange(r0 - half_width, r0 + half_width + step / 2, step)
    theta = (np.arange(rays) + 0.5) * (2 * math.pi / rays)
    rows = cy - np.sin(theta)[:, None] * t[None, :]
    cols = cx + np.cos(theta)[:, None] * t[None, :]
    # Array index = continuous coordinate - 0.5; samples beyond the frame are NaN and drop the ray.
    profile = ndimage.map_coordinates(gray, [rows - 0.5, cols - 0.5], order=1, mode="constant", cval=np.nan)
    ok = np.all(np.isfinite(profile), axis=1)
    profile = np.where(ok[:, None], profile, 0.0)
    third = t.size // 3
    inner = np.median(profile[:, :third], axis=1)
    outer = np.median(profile[:, -third:], axis=1)
    half = 0.5 * (inner + outer)
    above = profile >= half[:, None]
    falls = above[:, :-1] & ~above[:, 1:]
    # A clean edge falls once and never rises again: a port or occluder at the rim breaks that.
    ok &= (falls.sum(axis=1) == 1) & ((~above[:, :-1] & above[:, 1:]).sum(axis=1) == 0)
    contrast = inner - outer
    if ok.any():
        ok &= contrast > 0.5 * np.median(contrast[ok])
    k = np.argmax(falls, axis=1)
    idx = np.arange(rays)
    p0, p1 = profile[idx, k], profile[idx, k + 1]
    frac = np.divide(p0 - half, p0 - p1, out=np.full(rays, 0.5), where=p0 != p1)
    radius = t[k] + step * frac
    points = np.column_stack([cy - np.sin(theta) * radius, cx + np.cos(theta) * radius])
    return points, ok


def _fit_circle(points: FloatArray) -> tuple[float, float, float, FloatArray]:
    """Least-squares circle through (row, col) points: algebraic (Kasa) start, Gauss-Newton geometric."""
    y, x = points[:, 0], points[:, 1]
    design = np.column_stack([x, y, np.ones_like(x)])
    (d, e, f), *_ = np.linalg.lstsq(design, -(x * x + y * y), rcond=None)
    cx, cy = -d / 2, -e / 2
    r = math.sqrt(max(cx * cx + cy * cy - f, 1e-12))
    for _ in range(20):
        dx, dy = x - cx, y - cy
        dist = np.hypot(dx, dy)
        jac = np.column_stack([-dx / dist, -dy / dist, -np.ones_like(dist)])
        delta, *_ = np.linalg.lstsq(jac, -(dist - r), rcond=None)
        cx, cy, r = cx + delta[0], cy + delta[1], r + delta[2]
        if np.max(np.abs(delta)) < 1e-9:
            break
    return float(cx), float(cy), float(r), np.hypot(x - cx, y - cy) - r


def fit_image_circle(
    image: ArrayLike,
    *,
    camera_port_half_angle: float = 0.0,
    radial: Sequence[float] = (),
    rays: int = 1440,
    iterations: int = 3,
) -> CircleFit:
    """The image circle of a frame of the evenly lit sphere, to a small fraction of a pixel.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
        Black-subtracted linear frame (average several for low noise); vignetting may fall off radially.
    camera_port_half_angle : float
        Half-angle of the black port around the zenith, radians: the lit edge lies inside the image circle
        at ``port_edge_scale`` of its radius. 0 if the wall is seen up to the rim.
    radial : sequence of float
        The lens's radial correction (``FisheyeCalibration.radial``); only the scale from the lit edge
        to the 90-degree rim depends on it, by ``(1 - s^2) sum c_k s^2k`` (0.03 % for the stage's defaults).
    rays : int
        Radial rays sampled for edge points.
    iterations : int
        Refinements, each sampling rays from the last centre within a narrower band.

    The edge point on each ray is the 50 % crossing between the lit level just inside and the dark level
    just outside (bilinear samples, 0.1 px steps). Rays that leave the frame, see more than one edge or
    low contrast (ports, occluders, the laser spot at the rim) are dropped; points more than
    ``max(1 px, 4 sigma)`` off the fitted circle are rejected and the circle refitted.
    """
    gray = summed_channels(image)
    if rays < 16 or iterations < 1:
        raise InputError(f"rays must be >= 16 and iterations >= 1, got {rays} and {iterations}")
    scale = port_edge_scale(camera_port_half_angle, radial)
    cx, cy, r = _rough_disc(gray)
    half_width = max(8.0, 0.1 * r)
    residuals = np.zeros(0)
    points = np.zeros((0, 2))
    rejected = rays
    for _ in range(iterations):
        points, ok = _edge_points(gray, (cx, cy), r, half_width=half_width, rays=rays)
        keep = ok.copy()
        if keep.sum() < 10:
            raise InputError(f"image: only {int(keep.sum())} clean edge points on the lit disc's rim")
        for _ in range(5):
            cx, cy, r, residuals = _fit_circle(points[keep])
            sigma = 1.4826 * np.median(np.abs(residuals - np.median(residuals)))
            bad = np.abs(residuals) > max(1.0, 4 * sigma)
            if not bad.any():
                break
            keep[np.flatnonzero(keep)[bad]] = False
        points, rejected = points[keep], rays - int(keep.sum())
        half_width = 5.0
    return CircleFit(
        cx=cx,
        cy=cy,
        radius=r / scale,
        edge_radius=r,
        residual_rms_px=float(np.sqrt(np.mean(residuals**2))),
        points=points,
        rejected=rejected,
        width=gray.shape[1],
        height=gray.shape[0],
    )
