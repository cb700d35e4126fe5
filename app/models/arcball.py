"""Turning the environment with the mouse: a turntable, and an arcball (Shoemake 1992), in the relit
view's frame.

The turntable (``turntable_rotation``, a plain drag in the relighting window) turns about fixed axes: a
horizontal drag about the world's up (+z: the yaw of ``rotation.euler_to_matrix``), a vertical drag about
the view's right (the pitch the operator sees), ``TURNTABLE_DEG`` degrees for a drag across the widget's
shorter side; the horizon never rolls.

The arcball (``drag_rotation``, a drag with Shift) turns freely:

A widget point ``(x, y)`` (pixels, y down) lies on a unit sphere centred in the widget, of radius
``min(width, height) / 2``: inside the circle ``p = (u, v, sqrt(1 - u^2 - v^2))``, outside on its rim.
A drag from ``p0`` to ``p1`` turns by the angle between them about ``p0 x p1`` (this is the "rotate by
the arc" variant: a drag from the centre by half the radius turns 30 degrees, by the whole radius 90).
The screen's axes are the view's (``ViewFrame``): right, up and toward the viewer, so the turn is
carried into world coordinates, where it is applied to the environment after its present rotation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ViewFrame:
    """World directions (unit, (3,)) of the relit image's right, up, and back toward the viewer."""

    right: FloatArray
    up: FloatArray
    back: FloatArray

    @classmethod
    def looking_along(cls, forward: ArrayLike) -> ViewFrame:
        """The frame of a view along ``forward`` with world +z up (the relit image's row 0 at the top)."""
        f = np.asarray(forward, dtype=np.float64)
        f = f / np.linalg.norm(f)
        up = np.array([0.0, 0.0, 1.0]) - f[2] * f
        if np.linalg.norm(up) < 1e-6:  # looking straight up or down: take +y as up
            up = np.array([0.0, 1.0, 0.0]) - f[1] * f
        up /= np.linalg.norm(up)
        right = np.cross(f, up)
        return cls(right, up, -f)

    def to_world(self, screen: FloatArray) -> FloatArray:
        """A screen-frame vector (right, up, back components) in world coordinates."""
        return np.asarray(screen[0] * self.right + screen[1] * self.up + screen[2] * self.back)


def sphere_point(x: float, y: float, width: float, height: float) -> FloatArray:
    """The arcball point (3,) of widget pixel ``(x, y)`` (y down), screen frame."""
    radius = min(width, height) / 2.0
    u = (x - width / 2.0) / radius
    v = (height / 2.0 - y) / radius
    r2 = u * u + v * v
    if r2 <= 1.0:
        return np.array([u, v, math.sqrt(1.0 - r2)])
    r = math.sqrt(r2)
    return np.array([u / r, v / r, 0.0])


def axis_angle_matrix(axis: ArrayLike, angle: float) -> FloatArray:
    """Rotation (3, 3) by ``angle`` radians about unit ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.asarray(np.eye(3) + math.sin(angle) * cross + (1.0 - math.cos(angle)) * (cross @ cross))


TURNTABLE_DEG = 180.0  # the turn of a drag across the widget's shorter side
WORLD_UP = np.array([0.0, 0.0, 1.0])


def turntable_rotation(
    start: tuple[float, float], end: tuple[float, float], size: tuple[float, float], frame: ViewFrame
) -> FloatArray:
    """The world rotation (3, 3) of a turntable drag from ``start`` to ``end`` (widget pixels, y down) in a
    widget of ``size``: the horizontal movement turns about ``WORLD_UP`` (right: positive), then the
    vertical about the view's right (down: positive, as the arcball turns for a drag down its middle)."""
    per_pixel = math.radians(TURNTABLE_DEG) / min(size)
    yaw = axis_angle_matrix(WORLD_UP, (end[0] - start[0]) * per_pixel)
    pitch = axis_angle_matrix(frame.right, (end[1] - start[1]) * per_pixel)
    return np.asarray(pitch @ yaw)


def drag_rotation(
    start: tuple[float, float], end: tuple[float, float], size: tuple[float, float], frame: ViewFrame
) -> FloatArray:
    """The world rotation (3, 3) of a drag from ``start`` to ``end`` (widget pixels) in a widget of
    ``size`` (width, height); identity for no movement."""
    p0 = sphere_point(*start, *size)
    p1 = sphere_point(*end, *size)
    axis = np.cross(p0, p1)
    norm = float(np.linalg.norm(axis))
    if norm < 1e-12:
        return np.eye(3)
    angle = math.atan2(norm, float(np.dot(p0, p1)))
    return axis_angle_matrix(frame.to_world(axis / norm), angle)
