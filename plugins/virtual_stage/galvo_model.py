"""The two-mirror galvanometer scanner: galvo commands to laser rays in the sphere frame.

In the scanner's own frame the laser arrives along +x' and meets the x mirror (pivot at the origin, turning
about z', 45 degrees at rest), which sends it along +y' to the y mirror (pivot at (0, e, 0), turning about
x'), which sends it along +z', out of the scanner. ``e`` is the mirror separation: because the two mirrors
are apart, the rays of a scan do not meet in one point (the virtual camera is not a pinhole), and a
calibration must model it. Mechanical angle = ``gain (c + k c^3) + offset`` with ``c = command / 32768``;
each mirror turns the beam by twice its angle.

The scanner sits ``standoff`` outside the laser port, its z' axis aimed at the sphere centre, y' toward the
sphere's up (+z), then turned by the pose error (yaw, pitch, roll about the world axes through the mirror).
Positive x commands move the beam to the virtual camera's right, positive y commands up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dualstage.processing.rotation import euler_to_matrix

from .config import GalvoConfig, SphereConfig

FloatArray = NDArray[np.float64]

FULL_SCALE = 32768.0


def _reflect(d: FloatArray, n: FloatArray) -> FloatArray:
    return np.asarray(d - 2.0 * np.einsum("ij,ij->i", d, n)[:, None] * n, dtype=np.float64)


def laser_port_direction(sphere: SphereConfig) -> FloatArray:
    """Unit vector from the sphere centre to the laser port (its azimuth defines +x, DESIGN)."""
    el = math.radians(sphere.laser_port_elevation_deg)
    return np.array([math.cos(el), 0.0, math.sin(el)])


@dataclass(frozen=True)
class GalvoGeometry:
    """Where a scanner is and how its mirrors turn; ``rays`` maps commands to world rays."""

    position: FloatArray  # (3,) world position of the scanner frame's origin (the x mirror's pivot)
    rotation: FloatArray  # (3, 3) scanner frame -> world, columns x', y', z'
    separation: float  # mirror separation, sphere radii
    gain: tuple[float, float]  # radians of mechanical angle at c = 1
    offset: tuple[float, float]  # radians
    nonlinearity: tuple[float, float]

    @classmethod
    def from_config(cls, galvo: GalvoConfig, sphere: SphereConfig) -> GalvoGeometry:
        port = laser_port_direction(sphere)
        forward = -port
        up = np.array([0.0, 0.0, 1.0]) - forward[2] * forward
        up /= np.linalg.norm(up)
        x_axis = np.cross(up, forward)  # right-handed (x', y', z') with y' up, z' forward: x' = camera's left
        nominal = np.column_stack([x_axis, up, forward])
        pose = euler_to_matrix(
            math.radians(galvo.yaw_deg), math.radians(galvo.pitch_deg), math.radians(galvo.roll_deg)
        )
        separation = galvo.mirror_separation_m / sphere.radius_m
        rotation = pose @ nominal
        # At rest the y mirror's exit point sits `standoff` outside the port: put the x mirror behind it.
        exit_local = np.array([0.0, separation, 0.0])
        position = port * (1.0 + galvo.standoff) - rotation @ exit_local
        return cls(
            position=position,
            rotation=rotation,
            separation=separation,
            gain=(math.radians(galvo.gain_x_deg), math.radians(galvo.gain_y_deg)),
            offset=(math.radians(galvo.offset_x_deg), math.radians(galvo.offset_y_deg)),
            nonlinearity=(galvo.nonlinearity_x, galvo.nonlinearity_y),
        )

    def mirror_angles(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Mechanical angles (radians) of the x and y mirrors for commands ``x``, ``y`` (any float values)."""
        cx = np.asarray(x, dtype=np.float64) / FULL_SCALE
        cy = np.asarray(y, dtype=np.float64) / FULL_SCALE
        ax = self.gain[0] * (cx + self.nonlinearity[0] * cx**3) + self.offset[0]
        ay = self.gain[1] * (cy + self.nonlinearity[1] * cy**3) + self.offset[1]
        return ax, ay

    def local_rays(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Exit points on the y mirror and directions, in the scanner frame, each (N, 3)."""
        ax, ay = self.mirror_angles(np.ravel(x), np.ravel(y))
        n = ax.shape[0]
        d0 = np.tile([1.0, 0.0, 0.0], (n, 1))
        # x mirror: at rest its normal is (-1, 1, 0)/sqrt 2; turned by +ax about z' it sends the beam toward
        # -x' for positive commands, i.e. to the camera's right (x' is the camera's left).
        t1 = math.pi / 4 + ax
        n1 = np.column_stack([-np.sin(t1), np.cos(t1), np.zeros(n)])
        d1 = _reflect(d0, n1)
        # y mirror: at rest its normal is (0, -1, 1)/sqrt 2; turned by +ay about x' it tips the beam to +y'.
        t2 = math.pi / 4 + ay
        n2 = np.column_stack([np.zeros(n), -np.cos(t2), np.sin(t2)])
        c2 = np.array([0.0, self.separation, 0.0])
        t = np.einsum("j,ij->i", c2, n2) / np.einsum("ij,ij->i", d1, n2)
        hit = t[:, None] * d1
        d2 = _reflect(d1, n2)
        return hit, d2

    def rays(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """World origins (on the y mirror) and unit directions for commands ``x``, ``y``; each (N, 3)."""
        hit, d2 = self.local_rays(x, y)
        origins = self.position[None, :] + hit @ self.rotation.T
        directions = d2 @ self.rotation.T
        return origins, directions / np.linalg.norm(directions, axis=1, keepdims=True)


def enters_port(
    origins: FloatArray, directions: FloatArray, port: FloatArray, half_angle: float
) -> NDArray[np.bool_]:
    """Whether each ray from outside the sphere enters through the port cap (else it hits the outer wall)."""
    b = np.einsum("ij,ij->i", origins, directions)
    c = np.einsum("ij,ij->i", origins, origins) - 1.0
    disc = b * b - c
    t = -b - np.sqrt(np.clip(disc, 0.0, None))
    entry = origins + t[:, None] * directions
    return np.asarray((disc > 0) & (t > 0) & (entry @ port >= math.cos(half_angle)), dtype=bool)
