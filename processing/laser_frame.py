"""The laser frame: a two-mirror galvanometer scanner's commands as rays in the sphere frame.

In the scanner's own frame the laser arrives along +x' and meets the x mirror (pivot at the origin, turning
about z', 45 degrees at rest), which sends it along +y' to the y mirror (pivot at (0, e, 0), turning about
x'), which sends it along +z', out of the scanner. ``e`` is the mirror separation: because the two mirrors
are apart, the rays of a scan do not meet in one point (the virtual camera is not a pinhole), and a
calibration must model it. Mechanical angle = ``gain (c + k c^3) + offset`` with ``c = command / 32768``;
each mirror turns the beam by twice its angle. ``position`` and ``rotation`` place the scanner frame in the
world (sphere radii). Calibration (issue 6) fits these parameters; the virtual stage uses the same model.
Positive x commands move the beam to the virtual camera's right, positive y commands up, when the scanner's
x' axis is the virtual camera's left and y' its up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .rotation import check_rotation

FloatArray = NDArray[np.float64]

FULL_SCALE = 32768.0


def _reflect(d: FloatArray, n: FloatArray) -> FloatArray:
    return np.asarray(d - 2.0 * np.einsum("ij,ij->i", d, n)[:, None] * n, dtype=np.float64)


@dataclass(frozen=True)
class TwoMirrorScanner:
    """Where a scanner is and how its mirrors turn; ``rays`` maps commands to world rays."""

    position: FloatArray  # (3,) world position of the scanner frame's origin (the x mirror's pivot)
    rotation: FloatArray  # (3, 3) scanner frame -> world, columns x', y', z'
    separation: float  # mirror separation, sphere radii
    gain: tuple[float, float]  # radians of mechanical angle at c = 1
    offset: tuple[float, float]  # radians
    nonlinearity: tuple[float, float]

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

    def to_dict(self) -> dict[str, Any]:
        """Plain types for calibration files and dataset metadata."""
        return {
            "position": [float(v) for v in self.position],
            "rotation": [[float(v) for v in row] for row in self.rotation],
            "separation": self.separation,
            "gain": list(self.gain),
            "offset": list(self.offset),
            "nonlinearity": list(self.nonlinearity),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TwoMirrorScanner:
        """Inverse of ``to_dict``; ``InputError`` naming the field for a bad value."""
        try:
            position = np.asarray(data["position"], dtype=np.float64)
            rotation = np.asarray(data["rotation"], dtype=np.float64)
            scanner = cls(
                position=position,
                rotation=rotation,
                separation=float(data["separation"]),
                gain=(float(data["gain"][0]), float(data["gain"][1])),
                offset=(float(data["offset"][0]), float(data["offset"][1])),
                nonlinearity=(float(data["nonlinearity"][0]), float(data["nonlinearity"][1])),
            )
        except KeyError as exc:
            raise InputError(f"laser frame: missing field {exc.args[0]!r}") from None
        except (TypeError, ValueError, IndexError) as exc:
            raise InputError(f"laser frame: bad value ({exc})") from None
        if position.shape != (3,) or rotation.shape != (3, 3):
            raise InputError("laser frame: position must be 3 numbers and rotation a 3 x 3 matrix")
        check_rotation(rotation)
        return scanner
