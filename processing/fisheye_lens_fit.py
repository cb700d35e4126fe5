"""The fisheye lens's radial correction from features at known directions, and how far it is from equisolid.

``fit_radial`` fits the polynomial correction of ``processing.fisheye`` (``r = s + s (1 - s^2) sum c_k
s^(2k)``) to pixels of features whose world directions are known (laser spots, once the laser frame is),
with residuals in pixels and degrees; ``check_equisolid`` says how far a calibrated lens deviates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from . import fisheye
from .errors import InputError
from .fisheye import FisheyeCalibration
from .fisheye_fit import CircleFit, port_edge_scale


@dataclass(frozen=True)
class RadialFit:
    """A fitted radial correction and how well it maps the features.

    Attributes
    ----------
    radial : tuple of float
        Coefficients ``c_k`` of ``g(s) = s + s (1 - s^2) sum_k c_k s^2k`` (``FisheyeCalibration.radial``).
    radius : float
        Image-circle radius used, pixels (rescaled from the lit edge if a camera port was given).
    residual_rms_px, residual_max_px : float
        Distance between each feature's pixel and where the fitted model puts its direction, pixels.
    residual_rms_deg, residual_max_deg : float
        Angle between each feature's known direction and the direction the model gives its pixel, degrees
        as seen from the sphere centre.
    """

    radial: tuple[float, ...]
    radius: float
    residual_rms_px: float
    residual_max_px: float
    residual_rms_deg: float
    residual_max_deg: float


def fit_radial(
    rows: ArrayLike,
    cols: ArrayLike,
    directions: ArrayLike,
    circle: CircleFit,
    *,
    roll: float,
    terms: int = 2,
    camera_port_half_angle: float | None = None,
) -> RadialFit:
    """The radial correction from features of known world direction (laser spots), by linear least squares.

    Parameters
    ----------
    rows, cols : array_like, shape (K,)
        The features' continuous pixel coordinates.
    directions : array_like, shape (K, 3)
        Their directions from the sphere centre (need not be unit).
    circle : CircleFit
        The image circle (its ``radius`` is used as it is unless ``camera_port_half_angle`` is given).
    roll : float
        The camera roll, radians; it enters only the residuals (the radial equations ignore azimuth).
    terms : int
        Coefficients to fit; ``K`` must exceed it.
    camera_port_half_angle : float, optional
        Radians. Given, the image radius is re-derived from ``circle.edge_radius`` with each new
        correction (the lit edge sits at ``g(s_port) R``), so circle and lens are fitted together.

    For each feature the ideal radius ``s`` of its direction and the measured ``r`` of its pixel give one
    equation ``r - s = s (1 - s^2) sum_k c_k s^2k``, linear in ``c``.
    """
    row_a = np.asarray(rows, dtype=np.float64).ravel()
    col_a = np.asarray(cols, dtype=np.float64).ravel()
    dirs = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    if not (row_a.size == col_a.size == dirs.shape[0]) or row_a.size <= terms or terms < 1:
        raise InputError(
            f"need K > terms >= 1 features with matching rows, cols and directions, K={row_a.size}"
        )
    omega = fisheye.sphere_to_camera_ray(dirs)
    s = math.sqrt(2.0) * np.sin(np.arccos(np.clip(-omega[:, 2], -1.0, 1.0)) / 2.0)
    design = np.column_stack([s * (1 - s * s) * s ** (2 * k) for k in range(terms)])
    coeffs: tuple[float, ...] = ()
    radius = circle.radius
    for _ in range(50):  # the radius moves by ~(1 - s_port^2) of the correction: a few rounds converge
        r = np.hypot(col_a - circle.cx, circle.cy - row_a) / radius
        solution, *_ = np.linalg.lstsq(design, r - s, rcond=None)
        coeffs = tuple(float(c) for c in solution)
        if camera_port_half_angle is None:
            break
        previous, radius = radius, circle.edge_radius / port_edge_scale(camera_port_half_angle, coeffs)
        if abs(radius - previous) < 1e-10 * radius:
            break
    calib = FisheyeCalibration(
        width=circle.width,
        height=circle.height,
        cx=circle.cx,
        cy=circle.cy,
        radius=radius,
        roll=roll,
        radial=coeffs,
    )
    prow, pcol = fisheye.direction_to_pixel(calib, dirs)
    px = np.hypot(prow - row_a, pcol - col_a)
    seen = fisheye.pixel_to_direction(calib, row_a, col_a)
    unit = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    cross = np.linalg.norm(np.cross(seen, unit), axis=1)
    deg = np.degrees(np.arctan2(cross, np.einsum("ij,ij->i", seen, unit)))
    return RadialFit(
        coeffs,
        radius,
        float(np.sqrt(np.mean(px**2))),
        float(px.max()),
        float(np.sqrt(np.mean(deg**2))),
        float(deg.max()),
    )


@dataclass(frozen=True)
class EquisolidCheck:
    """How far a lens departs from the ideal equisolid mapping ``r = sqrt(2) sin(phi / 2)``.

    Attributes
    ----------
    max_px : float
        Largest ``|g(s) - s| R`` over the image circle, pixels.
    at_radius : float
        Normalised ideal radius ``s`` where it occurs.
    max_ray_deg : float
        Largest error in the camera-ray angle ``phi`` if the ideal model were used, degrees.
    max_wall_deg : float
        The same for the wall direction seen from the sphere centre (``2 phi``), degrees.
    """

    max_px: float
    at_radius: float
    max_ray_deg: float
    max_wall_deg: float


def check_equisolid(calib: FisheyeCalibration) -> EquisolidCheck:
    """How far ``calib``'s radial correction moves rays from the ideal equisolid lens (1001 radii)."""
    s = np.linspace(0.0, 1.0, 1001)
    r = fisheye._radial_forward(s, calib.radial)
    k = int(np.argmax(np.abs(r - s)))
    # A pixel at measured radius r sees phi from s = g^-1(r); the ideal model would read phi from r.
    dphi = 2.0 * (np.arcsin(r / math.sqrt(2.0)) - np.arcsin(s / math.sqrt(2.0)))
    ray = float(np.degrees(np.max(np.abs(dphi))))
    return EquisolidCheck(float(abs(r[k] - s[k]) * calib.radius), float(s[k]), ray, 2.0 * ray)
