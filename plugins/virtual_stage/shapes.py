"""Ray intersection with the scenes' shapes: spheres and flat discs, vectorised over many rays.

Lengths are in sphere radii (the world frame of DESIGN). ``intersect`` returns the distance to the first
hit beyond ``EPSILON`` (``inf`` for a miss) for rays of shape (N, 3); ``normal`` is the outward normal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Smallest accepted hit distance, sphere radii: keeps a ray leaving a surface from hitting it again.
EPSILON = 1e-9


@dataclass(frozen=True)
class Ball:
    """A sphere of ``radius`` about ``centre``."""

    centre: tuple[float, float, float]
    radius: float

    def intersect(self, origins: FloatArray, directions: FloatArray) -> FloatArray:
        rel = origins - np.asarray(self.centre)
        b = np.einsum("ij,ij->i", rel, directions)
        c = np.einsum("ij,ij->i", rel, rel) - self.radius**2
        disc = b * b - c
        root = np.sqrt(np.clip(disc, 0.0, None))
        near = -b - root
        far = -b + root
        t = np.where(near > EPSILON, near, np.where(far > EPSILON, far, np.inf))
        return np.where(disc > 0.0, t, np.inf)

    def normal(self, points: FloatArray) -> FloatArray:
        return np.asarray((points - np.asarray(self.centre)) / self.radius, dtype=np.float64)

    def bounding_radius(self) -> float:
        return float(np.linalg.norm(self.centre)) + self.radius

    def describe(self) -> dict[str, Any]:
        return {"shape": "sphere", "centre": list(self.centre), "radius": self.radius}


@dataclass(frozen=True)
class Disc:
    """A flat two-sided disc: centre, unit normal (its "up" side) and radius."""

    centre: tuple[float, float, float]
    normal_vector: tuple[float, float, float]
    radius: float

    def intersect(self, origins: FloatArray, directions: FloatArray) -> FloatArray:
        n = np.asarray(self.normal_vector)
        denom = directions @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((np.asarray(self.centre) - origins) @ n) / denom
        hit = origins + np.where(np.isfinite(t), t, 0.0)[:, None] * directions
        inside = np.einsum("ij,ij->i", hit - self.centre, hit - self.centre) <= self.radius**2
        return np.where((np.abs(denom) > 1e-15) & (t > EPSILON) & inside, t, np.inf)

    def normal(self, points: FloatArray) -> FloatArray:
        return np.broadcast_to(np.asarray(self.normal_vector), points.shape).copy()

    def bounding_radius(self) -> float:
        return float(np.hypot(np.linalg.norm(self.centre), self.radius))

    def describe(self) -> dict[str, Any]:
        return {
            "shape": "disc",
            "centre": list(self.centre),
            "normal": list(self.normal_vector),
            "radius": self.radius,
        }


Shape = Ball | Disc


def exit_point(origins: FloatArray, directions: FloatArray) -> FloatArray:
    """Where rays from inside the unit sphere meet its wall, shape (N, 3)."""
    b = np.einsum("ij,ij->i", origins, directions)
    c = np.einsum("ij,ij->i", origins, origins) - 1.0
    t = -b + np.sqrt(np.clip(b * b - c, 0.0, None))
    return np.asarray(origins + t[:, None] * directions, dtype=np.float64)
