"""A laser beam as a deterministic bundle of rays: a Gaussian cross-section and a small divergence.

``beam_rays`` spreads ``count`` rays over the beam's Gaussian profile (1/e^2 radius = half the diameter) on a
sunflower pattern with radii from the profile's inverse CDF, each with equal power, tilted outward in
proportion to their offset as a beam diverging from its waist. The same bundle every time: spot shapes and
caustics carry no sampling noise from frame to frame.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


def _basis(direction: FloatArray) -> tuple[FloatArray, FloatArray]:
    helper = np.array([0.0, 0.0, 1.0]) if abs(direction[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    a = np.cross(direction, helper)
    a /= np.linalg.norm(a)
    return a, np.cross(direction, a)


def beam_rays(
    origin: FloatArray, direction: FloatArray, *, radius: float, divergence: float, count: int
) -> tuple[FloatArray, FloatArray]:
    """Origins and unit directions, each of shape (count, 3), of a beam about one ray.

    Parameters
    ----------
    origin, direction : ndarray, shape (3,)
        The beam's axis (direction need not be unit).
    radius : float
        1/e^2 intensity radius, in the caller's length unit.
    divergence : float
        Full-angle divergence, radians.
    count : int
        Number of rays; 1 gives the axis alone.
    """
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    o = np.asarray(origin, dtype=np.float64)
    if count == 1:
        return o[None, :], d[None, :]
    a, b = _basis(d)
    index = np.arange(count)
    # Intensity exp(-2 r^2 / w^2) makes r Rayleigh of sigma w / 2: invert its CDF at stratified levels.
    level = (index + 0.5) / count
    r = 0.5 * radius * np.sqrt(-2.0 * np.log1p(-level))
    angle = index * GOLDEN_ANGLE
    offset = r[:, None] * (np.cos(angle)[:, None] * a + np.sin(angle)[:, None] * b)
    tilt = offset * (0.5 * divergence / radius)  # far-field half-angle at the 1/e^2 radius
    dirs = d + tilt
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    return o + offset, dirs
