"""Rotations of directions and environments: yaw/pitch/roll angles, quaternions, matrices.

Conventions (``docs/conventions.md``): yaw turns about +z (up), pitch about +y, roll about +x (the axis
toward the laser port, along which the virtual camera looks back at the object); the matrix is
``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``, all angles in radians, right-handed (counter-clockwise seen from
the positive axis). Rotating an environment by ``R`` gives ``L'(d) = L(R^-1 d)``: a light at direction ``d``
moves to ``R d``. Quaternions are ``(w, x, y, z)``, scalar first.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError

FloatArray = NDArray[np.float64]


def euler_to_matrix(yaw: float, pitch: float = 0.0, roll: float = 0.0) -> FloatArray:
    """Rotation matrix ``Rz(yaw) Ry(pitch) Rx(roll)``, shape ``(3, 3)``; angles in radians."""
    for name, value in (("yaw", yaw), ("pitch", pitch), ("roll", roll)):
        if not math.isfinite(value):
            raise InputError(f"rotation: {name} must be finite, got {value!r}")
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return np.asarray(rz @ ry @ rx)


def matrix_to_euler(matrix: ArrayLike) -> tuple[float, float, float]:
    """``(yaw, pitch, roll)`` in radians of a rotation matrix; pitch in [-pi/2, pi/2]."""
    m = check_rotation(matrix)
    pitch = math.asin(max(-1.0, min(1.0, -m[2, 0])))
    if abs(m[2, 0]) < 1.0 - 1e-12:
        yaw = math.atan2(m[1, 0], m[0, 0])
        roll = math.atan2(m[2, 1], m[2, 2])
    else:  # gimbal lock: only yaw - roll (or yaw + roll) is defined; put it all in yaw
        yaw = math.atan2(-m[0, 1], m[1, 1])
        roll = 0.0
    return yaw, pitch, roll


def quaternion_to_matrix(q: ArrayLike) -> FloatArray:
    """Rotation matrix of quaternion ``(w, x, y, z)``, which is normalised first; shape ``(3, 3)``."""
    qa = np.asarray(q, dtype=np.float64)
    if qa.shape != (4,) or not np.all(np.isfinite(qa)):
        got = np.asarray(q).tolist()
        raise InputError(f"quaternion must be four finite numbers (w, x, y, z), got {got!r}")
    n = float(np.linalg.norm(qa))
    if n < 1e-12:
        raise InputError("quaternion must not be zero")
    w, x, y, z = qa / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion(matrix: ArrayLike) -> FloatArray:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix."""
    m = check_rotation(matrix)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    qa = np.asarray(q)
    qa /= np.linalg.norm(qa)
    return -qa if qa[0] < 0 else qa


def rotate_directions(matrix: ArrayLike, directions: ArrayLike) -> FloatArray:
    """Apply rotation ``matrix`` (3, 3) to directions of shape ``(..., 3)``."""
    m = np.asarray(matrix, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    return np.asarray(d @ m.T)


def check_rotation(matrix: ArrayLike) -> FloatArray:
    """``matrix`` as a float64 (3, 3) array; :class:`InputError` unless it is a proper rotation."""
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise InputError(f"rotation matrix must be a finite 3x3 array, got shape {m.shape}")
    if not np.allclose(m @ m.T, np.eye(3), atol=1e-6) or np.linalg.det(m) < 0:
        raise InputError("rotation matrix must be orthonormal with determinant +1")
    return m
