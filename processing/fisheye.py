"""Fisheye geometry: image pixels <-> camera rays <-> directions on the sphere, and per-pixel solid angles.

The camera sits at the sphere's top pole (0, 0, 1) and looks down -z through an equisolid fisheye whose
image circle (radius ``R`` pixels, centre ``(cx, cy)``) holds the whole lower hemisphere of camera rays.
Continuous image coordinates put the centre of pixel ``(i, j)`` at ``(row, col) = (i + 0.5, j + 0.5)``.

- normalised image coordinates: ``u = (col - cx) / R``, ``v = (cy - row) / R``, ``r = hypot(u, v)``;
- equisolid model: the ideal radius of a ray at angle ``phi`` from the optical axis is
  ``s = sqrt(2) sin(phi / 2)``; the lens's measured radius is ``r = g(s)`` with the optional radial
  correction ``g(s) = s + s (1 - s^2) sum_k c_k s^(2k)`` (``g(0) = 0`` and ``g(1) = 1``, so the rim
  is always the 90-degree ray);
- camera ray: ``psi = atan2(v, u) + roll``, ``omega = (sin phi cos psi, sin phi sin psi, -cos phi)``;
- the ray meets the unit sphere at ``p = (-2 wz wx, -2 wz wy, 1 - 2 wz^2)``, the lighting direction seen
  from the centre, at ``2 phi`` from the nadir: the image centre sees the nadir, ``r = sqrt(2) sin(22.5 deg)``
  the equator, the rim the zenith.

A pixel of normalised area ``du dv`` covers ``8 cos(phi) du dv = 8 (1 - s^2) du dv`` steradians of the
sphere for the ideal lens; over the image circle that sums to ``4 pi``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from .errors import InputError

FloatArray = NDArray[np.float64]

#: Ideal normalised radius of the sphere's equator (camera ray at 45 degrees).
EQUATOR_RADIUS = math.sqrt(2.0) * math.sin(math.radians(22.5))


@dataclass(frozen=True)
class FisheyeCalibration:
    """Where the image circle lies in the camera frame and how the lens maps angles to radii.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    cx, cy : float
        Image-circle centre in continuous pixel coordinates (column, row); pixel centres at ``+0.5``.
    radius : float
        Image-circle radius in pixels: the image radius of the 90-degree camera ray.
    roll : float
        Camera roll about its optical axis, radians, added to the image azimuth ``atan2(v, u)``.
    radial : tuple of float
        Radial correction coefficients ``c_k`` of ``g(s) = s + s (1 - s^2) sum_k c_k s^(2k)``;
        empty for the ideal equisolid lens. ``g`` must be increasing on [0, 1].
    """

    width: int
    height: int
    cx: float
    cy: float
    radius: float
    roll: float = 0.0
    radial: tuple[float, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value <= 0:
                raise InputError(f"fisheye calibration: {name} must be a positive integer, got {value!r}")
        for name in ("cx", "cy", "radius", "roll"):
            value = getattr(self, name)
            if not isinstance(value, int | float | np.floating) or not math.isfinite(value):
                raise InputError(f"fisheye calibration: {name} must be a finite number, got {value!r}")
        if self.radius <= 0:
            raise InputError(f"fisheye calibration: radius must be positive, got {self.radius!r} px")
        object.__setattr__(self, "radial", tuple(float(c) for c in self.radial))
        if not all(math.isfinite(c) for c in self.radial):
            raise InputError(f"fisheye calibration: radial coefficients must be finite, got {self.radial!r}")
        if self.radial:
            s = np.linspace(0.0, 1.0, 2001)
            if np.any(_radial_derivative(s, self.radial) <= 0):
                raise InputError(
                    "fisheye calibration: radial correction "
                    f"{self.radial!r} is not increasing on [0, 1]; two rays would share one pixel"
                )

    @classmethod
    def centred(cls, size: int, *, margin: float = 0.0, roll: float = 0.0) -> FisheyeCalibration:
        """An ideal square ``size`` x ``size`` image with the circle centred, ``margin`` pixels inside."""
        return cls(width=size, height=size, cx=size / 2, cy=size / 2, radius=size / 2 - margin, roll=roll)

    def to_dict(self) -> dict[str, Any]:
        """Plain types for TOML/JSON files and dataset metadata."""
        return {
            "width": int(self.width),
            "height": int(self.height),
            "cx": float(self.cx),
            "cy": float(self.cy),
            "radius": float(self.radius),
            "roll": float(self.roll),
            "radial": list(self.radial),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str = "fisheye calibration") -> FisheyeCalibration:
        """Validate and build from ``to_dict`` output; errors name ``source`` and the field."""
        known = {"width", "height", "cx", "cy", "radius", "roll", "radial"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(f"{source}: unknown field(s) {', '.join(unknown)}")
        missing = sorted({"width", "height", "cx", "cy", "radius"} - set(data))
        if missing:
            raise InputError(f"{source}: missing field(s) {', '.join(missing)}")
        try:
            return cls(**{**data, "radial": tuple(data.get("radial", ()))})
        except InputError as exc:
            raise InputError(str(exc).replace("fisheye calibration", source, 1)) from None
        except TypeError as exc:
            raise InputError(f"{source}: {exc}") from None


def _radial_forward_and_derivative(s: FloatArray, radial: tuple[float, ...]) -> tuple[FloatArray, FloatArray]:
    """``g(s)`` and ``dg/ds`` together, for non-empty ``radial``: Horner's rule in ``s^2`` for both.

    ``g(s) = s + s (1 - s^2) p(s^2)`` with ``p(t) = sum_k c_k t^k``, so
    ``g'(s) = 1 + (1 - 3 s^2) p(s^2) + 2 s^2 (1 - s^2) p'(s^2)``. (Powers of an array are slow; this is
    what Newton's method in :func:`_radial_inverse` spends its time on.)
    """
    s2 = s * s
    poly = np.zeros_like(s)
    dpoly = np.zeros_like(s)  # p'(s^2), by the same recurrence: (t q)' = q + t q'
    for c in reversed(radial):
        dpoly = dpoly * s2 + poly
        poly = poly * s2 + c
    one_minus = 1.0 - s2
    return s + s * one_minus * poly, 1.0 + (1.0 - 3.0 * s2) * poly + 2.0 * s2 * one_minus * dpoly


def _radial_forward(s: FloatArray, radial: tuple[float, ...]) -> FloatArray:
    """Measured normalised radius ``r = g(s)`` for ideal equisolid radius ``s``."""
    if not radial:
        return s
    s2 = s * s
    poly = np.zeros_like(s)
    for c in reversed(radial):
        poly = poly * s2 + c
    return s + s * (1.0 - s2) * poly


def _radial_derivative(s: FloatArray, radial: tuple[float, ...]) -> FloatArray:
    """``dg/ds``."""
    if not radial:
        return np.ones_like(s)
    return _radial_forward_and_derivative(s, radial)[1]


def _radial_inverse(r: FloatArray, radial: tuple[float, ...]) -> FloatArray:
    """Ideal radius ``s`` with ``g(s) = r`` (Newton's method; ``g`` is increasing)."""
    if not radial:
        return r
    s = np.clip(r, 0.0, None).astype(np.float64, copy=True)
    for _ in range(50):
        g, slope = _radial_forward_and_derivative(s, radial)
        step = (g - r) / slope
        s -= step
        if np.all(np.abs(step) < 1e-15):
            break
    return s


def pixel_to_normalized(
    calib: FisheyeCalibration, rows: ArrayLike, cols: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Continuous pixel coordinates -> normalised image coordinates ``(u, v)`` (rim at radius 1)."""
    rows_a = np.asarray(rows, dtype=np.float64)
    cols_a = np.asarray(cols, dtype=np.float64)
    return (cols_a - calib.cx) / calib.radius, (calib.cy - rows_a) / calib.radius


def normalized_to_pixel(
    calib: FisheyeCalibration, u: ArrayLike, v: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Normalised image coordinates -> continuous pixel coordinates ``(rows, cols)``."""
    u_a = np.asarray(u, dtype=np.float64)
    v_a = np.asarray(v, dtype=np.float64)
    return calib.cy - v_a * calib.radius, calib.cx + u_a * calib.radius


def normalized_to_camera_ray(calib: FisheyeCalibration, u: ArrayLike, v: ArrayLike) -> FloatArray:
    """Normalised image coordinates -> unit camera rays in the world frame, shape ``u.shape + (3,)``.

    Points outside the image circle (``r > 1``) give NaN.
    """
    u_a = np.asarray(u, dtype=np.float64)
    v_a = np.asarray(v, dtype=np.float64)
    r = np.hypot(u_a, v_a)
    s = _radial_inverse(r, calib.radial)
    with np.errstate(invalid="ignore"):
        phi = 2.0 * np.arcsin(s / math.sqrt(2.0))
    psi = np.arctan2(v_a, u_a) + calib.roll
    ray = np.stack([np.sin(phi) * np.cos(psi), np.sin(phi) * np.sin(psi), -np.cos(phi)], axis=-1)
    ray[r > 1.0 + 1e-12] = np.nan
    return ray


def camera_ray_to_sphere(omega: ArrayLike) -> FloatArray:
    """Unit camera rays from the top pole -> the points they meet on the unit sphere (= directions)."""
    w = np.asarray(omega, dtype=np.float64)
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
    return np.stack([-2 * wz * wx, -2 * wz * wy, 1 - 2 * wz * wz], axis=-1)


def sphere_to_camera_ray(directions: ArrayLike) -> FloatArray:
    """Directions from the sphere centre -> the unit camera rays (from the top pole) that see them.

    ``directions`` need not be normalised; shape ``(..., 3)``. The zenith itself (the camera's own position)
    maps to the horizontal ray of azimuth zero: it is the whole rim, a single point on the sphere.
    """
    d = np.asarray(directions, dtype=np.float64)
    norm = np.linalg.norm(d, axis=-1, keepdims=True)
    if np.any(norm == 0) or not np.all(np.isfinite(d)):
        raise InputError("directions: every direction must be finite and non-zero")
    p = d / norm
    pz = np.clip(p[..., 2], -1.0, 1.0)
    k = np.sqrt(2.0 * (1.0 - pz))  # = -2 wz >= 0
    safe = k > 1e-300
    kk = np.where(safe, k, 1.0)
    wx = np.where(safe, p[..., 0] / kk, 1.0)
    wy = np.where(safe, p[..., 1] / kk, 0.0)
    wz = -k / 2.0
    ray = np.stack([wx, wy, wz], axis=-1)
    return np.asarray(ray / np.linalg.norm(ray, axis=-1, keepdims=True))


def camera_ray_to_normalized(calib: FisheyeCalibration, omega: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Unit camera rays (looking down, ``wz <= 0``) -> normalised image coordinates ``(u, v)``."""
    w = np.asarray(omega, dtype=np.float64)
    phi = np.arccos(np.clip(-w[..., 2], -1.0, 1.0))
    s = math.sqrt(2.0) * np.sin(phi / 2.0)
    r = _radial_forward(s, calib.radial)
    psi = np.arctan2(w[..., 1], w[..., 0]) - calib.roll
    return r * np.cos(psi), r * np.sin(psi)


def pixel_to_direction(calib: FisheyeCalibration, rows: ArrayLike, cols: ArrayLike) -> FloatArray:
    """Continuous pixel coordinates -> unit lighting directions on the sphere, shape ``rows.shape + (3,)``.

    NaN outside the image circle.
    """
    u, v = pixel_to_normalized(calib, rows, cols)
    return camera_ray_to_sphere(normalized_to_camera_ray(calib, u, v))


def direction_to_pixel(calib: FisheyeCalibration, directions: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Directions ``(..., 3)`` from the sphere centre -> continuous pixel coordinates ``(rows, cols)``."""
    u, v = camera_ray_to_normalized(calib, sphere_to_camera_ray(directions))
    return normalized_to_pixel(calib, u, v)


def pixel_centres(calib: FisheyeCalibration) -> tuple[FloatArray, FloatArray]:
    """Continuous coordinates of every pixel centre, two arrays of shape ``(height, width)``."""
    rows, cols = np.meshgrid(np.arange(calib.height) + 0.5, np.arange(calib.width) + 0.5, indexing="ij")
    return rows, cols


def direction_map(calib: FisheyeCalibration) -> FloatArray:
    """Unit lighting direction of every pixel centre, shape ``(height, width, 3)``; NaN outside the circle."""
    return pixel_to_direction(calib, *pixel_centres(calib))


def solid_angle_density(calib: FisheyeCalibration, u: ArrayLike, v: ArrayLike) -> FloatArray:
    """Steradians of sphere per unit normalised image area at ``(u, v)``; 0 outside the image circle.

    ``8 (1 - s^2) (s / r) (ds / dr)``, which is ``8 cos(phi)`` for the ideal lens.
    """
    u_a = np.asarray(u, dtype=np.float64)
    v_a = np.asarray(v, dtype=np.float64)
    r = np.hypot(u_a, v_a)
    inside = r <= 1.0
    rr = np.where(inside, r, 0.0)
    s = _radial_inverse(rr, calib.radial)
    if calib.radial:
        with np.errstate(invalid="ignore", divide="ignore"):
            # s / r tends to 1 / g'(0) at the centre
            slope = _radial_derivative(s, calib.radial)
            ratio = np.where(rr > 1e-12, s / np.where(rr > 1e-12, rr, 1.0), 1.0 / slope)
        jac = ratio / slope
    else:
        jac = np.ones_like(s)
    return np.where(inside, 8.0 * (1.0 - s * s) * jac, 0.0)


def solid_angle_map(calib: FisheyeCalibration, *, supersample: int = 4) -> FloatArray:
    """Steradians of the sphere each pixel sees, shape ``(height, width)``; sums to ``4 pi`` over the circle.

    Each pixel's share is integrated over ``supersample`` x ``supersample`` sub-pixel points, so pixels
    cut by the rim get only the part inside the image circle. A fresh array each call (the last few
    calibrations' maps are kept: relighting asks for the same one at every frame).
    """
    if supersample < 1:
        raise InputError(f"supersample must be at least 1, got {supersample}")
    try:
        kept = _kept_solid_angle_map(calib, supersample)
    except TypeError:  # unhashable (``radial`` given as a list): computed afresh
        kept = _solid_angle_map(calib, supersample)
    return kept.copy()


@functools.lru_cache(maxsize=4)
def _kept_solid_angle_map(calib: FisheyeCalibration, supersample: int) -> FloatArray:
    return _solid_angle_map(calib, supersample)


def _solid_angle_map(calib: FisheyeCalibration, supersample: int) -> FloatArray:
    offsets = (np.arange(supersample) + 0.5) / supersample
    total = np.zeros((calib.height, calib.width))
    rows0, cols0 = np.meshgrid(np.arange(calib.height), np.arange(calib.width), indexing="ij")
    for dr in offsets:
        for dc in offsets:
            u, v = pixel_to_normalized(calib, rows0 + dr, cols0 + dc)
            total += solid_angle_density(calib, u, v)
    pixel_area = 1.0 / (calib.radius * calib.radius)  # normalised area of one pixel
    return total * (pixel_area / supersample**2)


def valid_mask(calib: FisheyeCalibration) -> NDArray[np.bool_]:
    """Pixels whose centre lies inside the image circle, shape ``(height, width)``."""
    u, v = pixel_to_normalized(calib, *pixel_centres(calib))
    return np.asarray(np.hypot(u, v) < 1.0)


@dataclass(frozen=True)
class Port:
    """A black hole in the sphere wall: a cap of directions around ``direction``.

    Attributes
    ----------
    name : str
        What the port is for (``"camera"``, ``"laser"``, ``"stand"``).
    direction : tuple of 3 float
        Unit direction from the sphere centre to the port's centre, world frame.
    half_angle : float
        Angular radius of the cap seen from the sphere centre, radians.
    """

    name: str
    direction: tuple[float, float, float]
    half_angle: float

    def __post_init__(self) -> None:
        d = np.asarray(self.direction, dtype=np.float64)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0:
            raise InputError(f"port {self.name!r}: direction must be three finite numbers, not all zero")
        if not (0.0 <= self.half_angle < math.pi):
            raise InputError(
                f"port {self.name!r}: half_angle must be in [0, pi) radians, got {self.half_angle}"
            )
        object.__setattr__(self, "direction", tuple(float(x) for x in d / np.linalg.norm(d)))


def port_mask(calib: FisheyeCalibration, ports: tuple[Port, ...] | list[Port]) -> NDArray[np.bool_]:
    """Pixels whose lighting direction falls inside any of ``ports``, shape ``(height, width)``.

    Rim pixels whose centre lies just outside the image circle but which still cover part of it see the
    zenith (the whole rim is that one point), so they belong to any port that covers the zenith.
    """
    dirs = direction_map(calib)
    outside = ~np.all(np.isfinite(dirs), axis=-1)
    dirs[outside] = (0.0, 0.0, 1.0)
    mask = np.zeros((calib.height, calib.width), dtype=bool)
    for port in ports:
        mask |= dirs @ np.asarray(port.direction) >= math.cos(port.half_angle)
    return mask & (solid_angle_map(calib) > 0)


def port_coverage(
    calib: FisheyeCalibration, ports: tuple[Port, ...] | list[Port], *, samples: int = 8
) -> NDArray[np.float32]:
    """Share of each pixel's area that looks into any of ``ports``, shape ``(height, width)``, 0 to 1:
    ``samples`` x ``samples`` points per pixel within two pixels of a port's edge (of a change of
    ``port_mask``), the pixel centre elsewhere."""
    centre_mask = port_mask(calib, ports)
    cover = centre_mask.astype(np.float32)
    if not ports:
        return cover
    edge = ndimage.binary_dilation(centre_mask, iterations=2) & ~ndimage.binary_erosion(
        centre_mask, iterations=2, border_value=1
    )
    rows, cols = np.nonzero(edge)
    offsets = (np.arange(samples) + 0.5) / samples
    dr, dc = (a.ravel() for a in np.meshgrid(offsets, offsets, indexing="ij"))
    sub_rows, sub_cols = rows[:, None] + dr[None, :], cols[:, None] + dc[None, :]
    dirs = pixel_to_direction(calib, sub_rows, sub_cols)
    outside = ~np.all(np.isfinite(dirs), axis=-1)
    dirs[outside] = (0.0, 0.0, 1.0)  # past the rim: the zenith, as port_mask has it
    inside = np.zeros(sub_rows.shape, dtype=bool)
    for port in ports:
        inside |= dirs @ np.asarray(port.direction) >= math.cos(port.half_angle)
    cover[rows, cols] = inside.mean(axis=1)
    return cover


def wall_mask(calib: FisheyeCalibration, ports: tuple[Port, ...] | list[Port]) -> NDArray[np.bool_]:
    """Pixels that see wall only, shape ``(height, width)``: inside the image circle and no part in a
    port. A pixel straddling a port's edge records part of the port's black (a sensor integrates over its
    area): it measures neither the wall's brightness (the flat field) nor a reflectance function."""
    return np.asarray(valid_mask(calib) & (port_coverage(calib, ports) == 0), dtype=bool)


def object_mask(calib: FisheyeCalibration, object_radius: float) -> NDArray[np.bool_]:
    """Pixels whose view of the wall is blocked by an object of bounding radius ``object_radius``.

    The object is a ball at the sphere centre, ``object_radius`` in sphere radii (0 < a < 1); the camera at
    the top pole sees it inside the cone ``sin(phi) < a`` around its optical axis.
    """
    if not (0.0 <= object_radius < 1.0):
        raise InputError(f"object_radius must be in [0, 1) sphere radii, got {object_radius}")
    u, v = pixel_to_normalized(calib, *pixel_centres(calib))
    r = np.hypot(u, v)
    s = _radial_inverse(np.minimum(r, 1.0), calib.radial)
    phi = 2.0 * np.arcsin(s / math.sqrt(2.0))
    return np.asarray((np.sin(phi) < object_radius) & (r < 1.0))
