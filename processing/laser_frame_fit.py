"""Calibrating the laser frame: fit a ``TwoMirrorScanner`` to where its beam lands on the sphere wall.

For galvo commands ``(x, y)`` the fisheye sees the laser spot; its pixel gives the unit wall point ``m``
(the direction from the sphere centre, ``fisheye.pixel_to_direction``). The model ray ``o + t d`` meets
the unit sphere, from inside, at the far root of ``|o + t d| = 1`` (the scanner sits outside the laser
port: the near root is where the beam enters). ``fit_laser_frame`` finds the parameters that minimise the
angles, seen from the centre, between measured and predicted wall points, and drops bad spots at 5 sigma.

What wall points pin down (numbers per 0.01 degree of spot noise per axis, at the virtual stage's nominal
scanner; ``LaserFrameFit.covariance`` and ``ray_uncertainty_deg`` give them for any fit):

- Not at all: a turn of the whole scanner about the y mirror's axis with that mirror turned back by half
  as much gives exactly the same rays (the beam's path before the y mirror is never seen). The fit turns
  the scanner only about its y' and z' axes: 12 parameters, 10 with ``fix_nonlinearity``. The fitted
  ``offset[1]`` and pose then differ from a truth that was turned about x', its rays do not.
- Weakly, and it sets the ray accuracy: each mirror's gain against its pivot's distance from the far
  wall. The wall angle seen from the centre is ~(1 + |o|) times the beam angle, so a gain and a distance
  along the beam trade, told apart only by the wall's curvature, which grows with the beam angle:
  gain_x (whose pivot is ``separation`` further back) is known to 0.85 % with an 11 x 11 grid of
  +-16000 commands and 0.12 % with 15 x 15 of +-28000; the rays of the +-12000 scan region then to
  0.083 and 0.018 degrees rms. Fit over the widest grid the port allows.
- Only for the origins: the x mirror's position along y' against the separation (correlation -0.997,
  1.6 mm at +-28000): it moves the ray origins, not the directions.
- Well: the roll about the beam (0.001 degrees), the y offset and gain, the cubic terms (1.5e-4 at
  +-28000; correlated 0.5 with the gains), and the x offset, correlated 0.66 with the turn about y'.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from .errors import InputError
from .laser_frame import TwoMirrorScanner

FloatArray = NDArray[np.float64]

PARAMETER_NAMES = (
    "position_x",
    "position_y",
    "position_z",
    "rotation_y'",
    "rotation_z'",
    "separation",
    "gain_x",
    "gain_y",
    "offset_x",
    "offset_y",
    "nonlinearity_x",
    "nonlinearity_y",
)
#: Fewest spots a fit accepts: two angles each, 30 numbers for at most 12 unknowns.
MIN_POINTS = 15


@dataclass(frozen=True)
class LaserFrameFit:
    """A fitted scanner and how well it explains the measured wall points.

    Attributes
    ----------
    scanner : TwoMirrorScanner
    residuals_deg : ndarray, shape (N,)
        Angle between each measured and predicted wall point, degrees, seen from the sphere centre
        (for every input point, outliers included).
    inliers : ndarray of bool, shape (N,)
        The points the final fit used.
    rms_deg, max_deg : float
        Root mean square and largest residual of the inliers, degrees.
    n_used : int
        Number of inliers.
    parameter_names : tuple of str
        Names of the fitted parameters (positions in sphere radii, angles in radians).
    covariance : ndarray, shape (P, P)
        Covariance of the parameters (``parameter_names``, about ``scanner``; the rotations as small turns
        about its own y' and z' axes) from the Jacobian and the residual scatter.
    """

    scanner: TwoMirrorScanner
    residuals_deg: FloatArray
    inliers: NDArray[np.bool_]
    rms_deg: float
    max_deg: float
    n_used: int
    parameter_names: tuple[str, ...]
    covariance: FloatArray

    @property
    def standard_errors(self) -> FloatArray:
        """One-sigma uncertainty of each parameter, shape (P,)."""
        return np.sqrt(np.diag(self.covariance))


class RayErrors(NamedTuple):
    """Per command: angle between two scanners' ray directions (degrees) and between origins (radii)."""

    direction_deg: FloatArray
    origin_distance: FloatArray


def rotation_from_vector(rotvec: ArrayLike) -> FloatArray:
    """Rotation matrix (3, 3) of rotation vector ``rotvec`` (axis times angle in radians; Rodrigues)."""
    w = np.asarray(rotvec, dtype=np.float64)
    angle = float(np.linalg.norm(w))
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if angle < 1e-12:
        return np.asarray(np.eye(3) + k)
    k /= angle
    return np.asarray(np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k))


def predicted_wall_points(scanner: TwoMirrorScanner, commands: ArrayLike) -> FloatArray:
    """Where the scanner's rays for ``commands`` (N, 2) meet the unit sphere from inside, (N, 3).

    A ray that misses the sphere gets the unit vector toward its closest approach to the centre (a
    continuous stand-in, so that a fit passing through such poses does not break).
    """
    c = _commands(commands)
    origins, directions = scanner.rays(c[:, 0], c[:, 1])
    b = np.einsum("ij,ij->i", origins, directions)
    cc = np.einsum("ij,ij->i", origins, origins) - 1.0
    t = -b + np.sqrt(np.clip(b * b - cc, 0.0, None))
    p = origins + t[:, None] * directions
    return np.asarray(p / np.linalg.norm(p, axis=1, keepdims=True))


def angles_deg(a: FloatArray, b: FloatArray) -> FloatArray:
    """Angle between rows of ``a`` and ``b`` (N, 3), degrees (atan2 form: exact near 0)."""
    cross = np.linalg.norm(np.cross(a, b), axis=1)
    return np.asarray(np.degrees(np.arctan2(cross, np.einsum("ij,ij->i", a, b))), dtype=np.float64)


def ray_errors_deg(fitted: TwoMirrorScanner, truth: TwoMirrorScanner, commands: ArrayLike) -> RayErrors:
    """How far ``fitted``'s rays are from ``truth``'s at ``commands`` (N, 2): directions in degrees and
    origins (the exit points on the y mirror) in sphere radii, each shape (N,)."""
    c = _commands(commands)
    of, df = fitted.rays(c[:, 0], c[:, 1])
    ot, dt = truth.rays(c[:, 0], c[:, 1])
    return RayErrors(angles_deg(df, dt), np.linalg.norm(of - ot, axis=1))


def _commands(commands: ArrayLike) -> FloatArray:
    c = np.asarray(commands, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 2 or not np.all(np.isfinite(c)):
        raise InputError(f"commands must be a finite (N, 2) array of galvo x, y, got shape {c.shape}")
    return c


def _tangent_basis(m: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit vectors per row of ``m`` (N, 3) spanning the plane perpendicular to it."""
    helper = np.where(np.abs(m[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    e1 = np.cross(m, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(m, e1)


class ScannerParameters:
    """The fitted parameter vector (``names``) <-> scanner, the rotation as small turns about the y' and z'
    axes of ``initial``'s pose; nonlinearity kept at ``initial``'s when ``fix_nonlinearity``."""

    def __init__(self, initial: TwoMirrorScanner, *, fix_nonlinearity: bool) -> None:
        self.base_rotation = initial.rotation
        self.fixed_nonlinearity = initial.nonlinearity
        self.fit_nonlinearity = not fix_nonlinearity
        self.names = PARAMETER_NAMES if self.fit_nonlinearity else PARAMETER_NAMES[:10]

    def vector(self, s: TwoMirrorScanner) -> FloatArray:
        head = [*s.position, 0.0, 0.0, s.separation, *s.gain, *s.offset]
        return np.array(head + (list(s.nonlinearity) if self.fit_nonlinearity else []))

    def scanner(self, p: FloatArray) -> TwoMirrorScanner:
        nonlinearity = (float(p[10]), float(p[11])) if self.fit_nonlinearity else self.fixed_nonlinearity
        return TwoMirrorScanner(
            position=np.array(p[0:3]),
            rotation=self.base_rotation @ rotation_from_vector([0.0, p[3], p[4]]),
            separation=float(p[5]),
            gain=(float(p[6]), float(p[7])),
            offset=(float(p[8]), float(p[9])),
            nonlinearity=nonlinearity,
        )


def _kabsch(a: FloatArray, b: FloatArray) -> FloatArray:
    """The rotation R (3, 3) minimising sum |R a_i - b_i|^2 over rows of ``a``, ``b`` (N, 3)."""
    u, _, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt))
    return np.asarray(u @ np.diag([1.0, 1.0, d]) @ vt)


def _prealign(initial: TwoMirrorScanner, commands: FloatArray, measured: FloatArray) -> TwoMirrorScanner:
    """Turn the initial scanner about its rays' mean origin so that they point at the measured spots.

    Least squares from a pose tens of degrees off (the stage allows a roll of +-180) can stall; this
    closed-form step leaves it a few tenths of a degree to go."""
    origins, directions = initial.rays(commands[:, 0], commands[:, 1])
    toward = measured - origins
    toward /= np.linalg.norm(toward, axis=1, keepdims=True)
    turn = _kabsch(directions, toward)
    pivot = origins.mean(axis=0)
    return TwoMirrorScanner(
        position=pivot + turn @ (initial.position - pivot),
        rotation=turn @ initial.rotation,
        separation=initial.separation,
        gain=initial.gain,
        offset=initial.offset,
        nonlinearity=initial.nonlinearity,
    )


def fit_laser_frame(
    commands: ArrayLike,
    wall_points: ArrayLike,
    *,
    initial: TwoMirrorScanner,
    fix_nonlinearity: bool = False,
    reject_sigma: float = 5.0,
    max_rounds: int = 5,
) -> LaserFrameFit:
    """The ``TwoMirrorScanner`` whose rays meet the sphere wall where the laser spots were seen.

    Fitted (module docstring): position (3), the pose turned about the scanner's y' and z' axes (2; the
    turn about x' is invisible and kept from the start), separation, gains (2), offsets (2) and, unless
    ``fix_nonlinearity``, the cubic terms (2). Angular residuals as seen from the sphere centre; spots
    more than ``reject_sigma`` off are dropped and the fit repeated until the set of inliers settles.

    Parameters
    ----------
    commands : array_like, shape (N, 2)
        Galvo commands ``(x, y)``, command units (+-32768 full scale).
    wall_points : array_like, shape (N, 3)
        Unit vectors from the sphere centre to the measured laser spots (world frame).
    initial : TwoMirrorScanner
        Starting guess (the nominal design); its pose may be off by any rotation (a closed-form turn
        toward the spots comes first).
    fix_nonlinearity : bool
        Keep the initial cubic terms (known from the galvo's data sheet) instead of fitting them.
    reject_sigma : float
        Points whose residual exceeds this many sigma (per axis, robustly estimated) are dropped.
    max_rounds : int
        Most rejection rounds.

    Returns
    -------
    LaserFrameFit
    """
    c = _commands(commands)
    m = np.asarray(wall_points, dtype=np.float64)
    if m.shape != (c.shape[0], 3) or not np.all(np.isfinite(m)):
        raise InputError(
            f"wall points must be a finite (N, 3) array matching commands {c.shape}, got {m.shape}"
        )
    m = m / np.linalg.norm(m, axis=1, keepdims=True)
    if c.shape[0] < MIN_POINTS:
        raise InputError(f"laser frame fit needs at least {MIN_POINTS} spots, got {c.shape[0]}")
    start = _prealign(initial, c, m)
    model = ScannerParameters(start, fix_nonlinearity=fix_nonlinearity)
    e1, e2 = _tangent_basis(m)

    def residuals_of(mod: ScannerParameters, q: FloatArray, keep: NDArray[np.bool_]) -> FloatArray:
        # Tangent-plane components of the predicted point's offset: radians for small errors.
        d = predicted_wall_points(mod.scanner(q), c[keep]) - m[keep]
        return np.concatenate([np.einsum("ij,ij->i", d, e1[keep]), np.einsum("ij,ij->i", d, e2[keep])])

    def residuals(q: FloatArray, keep: NDArray[np.bool_]) -> FloatArray:
        return residuals_of(model, q, keep)

    keep = np.ones(c.shape[0], dtype=bool)
    # A robust first pass: gross outliers must not drag the pose before they can be recognised.
    p = least_squares(
        residuals, model.vector(start), args=(keep,), x_scale="jac", loss="soft_l1", f_scale=1e-2
    ).x
    for round_ in range(max_rounds + 1):
        p = least_squares(residuals, p, args=(keep,), x_scale="jac", xtol=1e-12, ftol=1e-12).x
        angle = angles_deg(predicted_wall_points(model.scanner(p), c), m)
        # Per-axis sigma from the median squared angle (r^2 of a 2-D normal has median 2 ln2 sigma^2).
        sigma = math.sqrt(float(np.median(angle[keep] ** 2)) / (2.0 * math.log(2.0)))
        new_keep = angle <= reject_sigma * max(sigma, 1e-6)
        if round_ == max_rounds or new_keep.sum() < MIN_POINTS or np.array_equal(new_keep, keep):
            break
        keep = new_keep
    scanner = model.scanner(p)
    angle = angles_deg(predicted_wall_points(scanner, c), m)
    # Covariance about the fitted scanner (a model centred there), scaled by the residual scatter.
    final = ScannerParameters(scanner, fix_nonlinearity=fix_nonlinearity)
    q0 = final.vector(scanner)
    jac = numerical_jacobian(lambda q: residuals_of(final, q, keep), q0)
    dof = max(1, jac.shape[0] - q0.size)
    variance = float(np.sum(residuals_of(final, q0, keep) ** 2)) / dof
    return frame_fit(scanner, angle, keep, final.names, np.linalg.pinv(jac.T @ jac) * variance)


def frame_fit(
    scanner: TwoMirrorScanner,
    residuals_deg: FloatArray,
    inliers: NDArray[np.bool_],
    names: tuple[str, ...],
    covariance: FloatArray,
) -> LaserFrameFit:
    """A ``LaserFrameFit`` with its summary figures (rms, max, count) taken over the ``inliers``."""
    used = residuals_deg[inliers]
    return LaserFrameFit(
        scanner=scanner,
        residuals_deg=residuals_deg,
        inliers=inliers,
        rms_deg=float(np.sqrt(np.mean(used**2))),
        max_deg=float(used.max()),
        n_used=int(inliers.sum()),
        parameter_names=names,
        covariance=covariance,
    )


def numerical_jacobian(fn: Callable[[FloatArray], FloatArray], q0: FloatArray) -> FloatArray:
    """Central differences of ``fn`` at ``q0``; steps suit radians and sphere radii alike."""
    step = 1e-6
    cols = [(fn(q0 + step * e) - fn(q0 - step * e)) / (2 * step) for e in np.eye(q0.size)]
    return np.stack(cols, axis=-1)


def ray_uncertainty_deg(fit: LaserFrameFit, commands: ArrayLike) -> FloatArray:
    """One-sigma uncertainty (degrees) of the fitted ray direction at each of ``commands`` (N, 2), (N,).

    Propagates ``fit.covariance``: what a calibration with this many spots of this scatter, over this
    grid, can promise about its rays (the acceptance figure), without knowing the truth.
    """
    c = _commands(commands)
    model = ScannerParameters(fit.scanner, fix_nonlinearity=len(fit.parameter_names) < len(PARAMETER_NAMES))
    q0 = model.vector(fit.scanner)

    def directions(q: FloatArray) -> FloatArray:
        return model.scanner(q).rays(c[:, 0], c[:, 1])[1].ravel()

    jac = numerical_jacobian(directions, q0).reshape(c.shape[0], 3, q0.size)
    var = np.einsum("nip,pq,niq->n", jac, fit.covariance, jac)
    return np.asarray(np.degrees(np.sqrt(np.clip(var, 0.0, None))), dtype=np.float64)
