"""The laser frame and the fisheye's radial correction fitted together to the laser spots' pixels.

A lens that departs from its nominal radial correction moves every spot's pixel radially; fitted alone,
the laser frame takes that distortion in (a first radial term off by 0.01 to 0.035 put the rays 0.3 to
1.0 degrees off). The spots are known features in the issue's sense only once the scanner is known, and
the scanner only once the lens is, so the two are fitted at once: the scanner's ray for each command
meets the wall (``predicted_wall_points``), the fisheye projects that point (``direction_to_pixel``)
with the fitted centre and roll, the trial radial correction, and the image radius that correction gives
the lit edge (``circle.edge_radius / g(s_port)``), and the pixel offsets from the seen spots are
minimised. What separates lens from scanner: the radial correction moves points along lines through the
image centre (the bottom pole), the scanner's gains along its own command axes; over a grid as wide as
the port allows they differ enough (the virtual stage's radial terms come out to about 3e-5 and 2e-4).

The roll is not fitted here: turning the camera about its axis and the scanner about the vertical gives
the same pixels. It comes from the laser port (``fisheye_roll_fit``), and its error turns every ray.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from . import fisheye
from .errors import InputError
from .fisheye import FisheyeCalibration
from .fisheye_fit import CircleFit, port_edge_scale
from .laser_frame import TwoMirrorScanner
from .laser_frame_fit import (
    LaserFrameFit,
    ScannerParameters,
    angles_deg,
    fit_laser_frame,
    frame_fit,
    numerical_jacobian,
    predicted_wall_points,
)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LaserLensFit:
    """The scanner and lens fitted together.

    Attributes
    ----------
    laser : LaserFrameFit
        The scanner, its per-spot angular residuals (degrees, seen from the centre, through the fitted
        lens), inliers, and the covariance of its parameters with the lens's uncertainty folded in.
    fisheye : FisheyeCalibration
        Centre and roll as given; ``radius`` and ``radial`` fitted.
    radial_uncertainty : tuple of float
        One-sigma uncertainty of each radial coefficient.
    residual_rms_px, residual_max_px : float
        Distance between each inlier spot's pixel and where the fitted model puts it, pixels.
    nominal_rms_deg : float
        Rms angular residual of the laser frame fitted with the starting radial correction: how much the
        lens term explains.
    """

    laser: LaserFrameFit
    fisheye: FisheyeCalibration
    radial_uncertainty: tuple[float, ...]
    residual_rms_px: float
    residual_max_px: float
    nominal_rms_deg: float


def _lens(circle: CircleFit, roll: float, radial: Sequence[float], port: float | None) -> FisheyeCalibration:
    radius = circle.radius if port is None else circle.edge_radius / port_edge_scale(port, radial)
    return FisheyeCalibration(
        width=circle.width,
        height=circle.height,
        cx=circle.cx,
        cy=circle.cy,
        radius=radius,
        roll=roll,
        radial=tuple(float(c) for c in radial),
    )


def fit_laser_frame_and_lens(
    commands: ArrayLike,
    rows: ArrayLike,
    cols: ArrayLike,
    circle: CircleFit,
    *,
    roll: float,
    initial: TwoMirrorScanner,
    radial: Sequence[float] = (),
    terms: int = 2,
    camera_port_half_angle: float | None = None,
    fix_nonlinearity: bool = False,
) -> LaserLensFit:
    """Fit the ``TwoMirrorScanner`` and the lens's ``terms`` radial coefficients to laser spots.

    Parameters
    ----------
    commands : array_like, shape (N, 2)
        Galvo commands of the spots, command units.
    rows, cols : array_like, shape (N,)
        Their pixels, continuous coordinates (pixel centres at +0.5).
    circle : CircleFit
        The image circle (centre kept; radius re-derived from ``edge_radius`` if a port is given).
    roll : float
        Camera roll, radians (from the laser port; not fitted, module docstring).
    initial : TwoMirrorScanner
        Starting guess of the scanner (the nominal design).
    radial : sequence of float
        Starting radial correction (the nominal lens); padded with zeros to ``terms``.
    terms : int
        Radial coefficients to fit (0: the lens is kept as given and only the scanner is fitted).
    camera_port_half_angle : float, optional
        Radians; given, the image radius follows each trial correction as ``fit_image_circle`` derives it.
    fix_nonlinearity : bool
        Keep the scanner's cubic terms (``fit_laser_frame``).

    First the scanner alone through the starting lens (``fit_laser_frame``: its outlier rejection picks
    the inliers), then scanner and lens together by least squares on pixel offsets of the inliers.
    """
    c = np.asarray(commands, dtype=np.float64)
    row_a = np.asarray(rows, dtype=np.float64).ravel()
    col_a = np.asarray(cols, dtype=np.float64).ravel()
    if c.ndim != 2 or c.shape != (row_a.size, 2) or col_a.size != row_a.size:
        raise InputError(
            "commands (N, 2), rows (N,) and cols (N,) must match, "
            f"got {c.shape}, {row_a.shape}, {col_a.shape}"
        )
    if not 0 <= terms <= 4:
        raise InputError(f"terms: 0 to 4 radial coefficients, got {terms}")
    start_radial = (tuple(float(v) for v in radial) + (0.0,) * terms)[: max(terms, len(tuple(radial)))]
    lens0 = _lens(circle, roll, start_radial, camera_port_half_angle)
    first = fit_laser_frame(
        c, fisheye.pixel_to_direction(lens0, row_a, col_a), initial=initial, fix_nonlinearity=fix_nonlinearity
    )
    keep = first.inliers
    fixed_tail = start_radial[terms:]

    def pixel_offsets(model: ScannerParameters, q: FloatArray) -> FloatArray:
        n = len(model.names)
        lens = _lens(circle, roll, (*q[n:], *fixed_tail), camera_port_half_angle)
        wall = predicted_wall_points(model.scanner(q[:n]), c[keep])
        prow, pcol = fisheye.direction_to_pixel(lens, wall)
        return np.concatenate([prow - row_a[keep], pcol - col_a[keep]])

    start = ScannerParameters(first.scanner, fix_nonlinearity=fix_nonlinearity)
    q0 = np.concatenate([start.vector(first.scanner), start_radial[:terms]])
    q = least_squares(lambda v: pixel_offsets(start, v), q0, x_scale="jac", xtol=1e-12, ftol=1e-12).x
    n = len(start.names)
    scanner = start.scanner(q[:n])
    lens = _lens(circle, roll, (*q[n:], *fixed_tail), camera_port_half_angle)

    # Covariance about the solution, the scanner's rotations as turns about its own axes (as
    # ``ray_uncertainty_deg`` expects), scaled by the pixel scatter.
    final = ScannerParameters(scanner, fix_nonlinearity=fix_nonlinearity)
    p0 = np.concatenate([final.vector(scanner), q[n:]])
    offsets = pixel_offsets(final, p0)
    jac = numerical_jacobian(lambda v: pixel_offsets(final, v), p0)
    variance = float(offsets @ offsets) / max(1, jac.shape[0] - p0.size)
    covariance = np.linalg.pinv(jac.T @ jac) * variance
    seen = fisheye.pixel_to_direction(lens, row_a, col_a)
    angle = angles_deg(predicted_wall_points(scanner, c), seen)
    px = np.hypot(*offsets.reshape(2, -1))
    laser = frame_fit(scanner, angle, keep, final.names, covariance[:n, :n])
    return LaserLensFit(
        laser=laser,
        fisheye=lens,
        radial_uncertainty=tuple(float(v) for v in np.sqrt(np.diag(covariance)[n:])),
        residual_rms_px=float(np.sqrt(np.mean(px**2))),
        residual_max_px=float(px.max()),
        nominal_rms_deg=first.rms_deg,
    )


def radial_error_px(a: FisheyeCalibration, b: FisheyeCalibration) -> float:
    """Largest difference, pixels, between the image radii two lenses give the same rays (1001 radii)."""
    s = np.linspace(0.0, 1.0, 1001)
    ra = fisheye._radial_forward(s, a.radial) * a.radius
    rb = fisheye._radial_forward(s, b.radial) * b.radius
    return float(np.max(np.abs(ra - rb)))
