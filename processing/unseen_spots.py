"""Mirror light the stage cannot see: the spot a scan point sent into a port or onto the hidden wall.

The fisheye sees the sphere's wall except its ports (the camera's own, the laser's) and the wall the
object hides from it. A mirror scan point whose reflected beam lands there leaves little or nothing in its
reflectance function: the field holds 20-60 % of the mirror's reflectance instead of all of it, and the
relit pixel is dark where the environment in that direction would light it. Such points come in patches
(the port's reflection in the ball), surrounded by points whose spot the stage sees whole.

``unseen_spots`` infers, for each such point, the light it lost and where it went, from those neighbours
alone: a mirror's reflected direction varies smoothly over its surface, and so does its reflectance.

- A *mirror-like* point is covered (``alpha`` at least ``COVERED``, or unknown) and holds at least
  ``SPOT_SHARE`` of its field's energy in compact spots. Its direction is the energy-weighted mean of its
  spots' wall directions.
- Around each covered point, the mirror-like points within ``reach`` scan steps give the local
  reflectance (the 75th percentile of their field energies: the neighbours that lost light too sit
  below it); those within ``WHOLE`` of it saw their spot whole.
- A point whose field holds less than ``DEFICIT`` of the local reflectance, with at least
  ``min_neighbours`` whole neighbours, lost the difference (per channel: the whole neighbours' median
  minus its own field energy). Its direction is a least-squares plane through the whole neighbours'
  direction vectors over the scan grid (weighted by the inverse squared distance), evaluated at the point
  and normalised: the mirror's map from scan position to direction continued across the patch.
- The light is inferred only where that direction is one the stage does not see (``hidden``: the spot's
  window there reaches a port, the hidden wall or the edge of the fisheye's view): a deficit with a seen
  direction is the object's own (glass near its rim sends light into wide lobes, not lost), and stays.

Diffuse and glossy scan points have no compact spots, so they are never mirror-like and nothing is
inferred near them. Everything is on the scan grid ``(R, C)``: at 32 x 32 points this takes milliseconds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: A point is covered from this matte on (``beam_matte.SNAP`` below 1).
COVERED = 0.98
#: Share of a point's field energy in compact spots that makes it mirror-like.
SPOT_SHARE = 0.8
#: A neighbour within this share of the local reflectance saw its spot whole.
WHOLE = 0.95
#: A point below this share of the local reflectance lost light into what the stage does not see.
DEFICIT = 0.9


@dataclass(frozen=True)
class UnseenLight:
    """What ``unseen_spots`` inferred on the scan grid.

    Attributes
    ----------
    lost : ndarray, shape (R, C, 3)
        Fraction of the beam each point sent where the stage does not see, per channel; 0 where none.
    reflectance : ndarray, shape (R, C, 3)
        A filled point's whole reflectance: its field's energy plus ``lost``; 0 elsewhere.
    direction : ndarray, shape (R, C, 3)
        Unit wall direction (stage frame) it went in; 0 where nothing is filled.
    filled : ndarray of bool, shape (R, C)
        The points given light.
    """

    lost: FloatArray
    reflectance: FloatArray
    direction: FloatArray
    filled: NDArray[np.bool_]


def spot_directions(directions: FloatArray, energy: FloatArray, count: NDArray[np.integer]) -> FloatArray:
    """(R, C, 3): each point's energy-weighted mean spot direction, unit; 0 without spots.

    ``directions`` (R, C, S, 3) unit, ``energy`` (R, C, S, 3), ``count`` (R, C) spots used."""
    used = np.arange(directions.shape[2])[None, None, :] < np.asarray(count)[..., None]
    weight = np.where(used, np.clip(energy.mean(axis=-1), 0.0, None), 0.0)
    # Unused slots may hold anything (a position off the fisheye's circle maps to NaN).
    mean = np.einsum("rcs,rcsk->rck", weight, np.where(used[..., None], directions, 0.0))
    norm = np.linalg.norm(mean, axis=-1, keepdims=True)
    return np.asarray(np.divide(mean, norm, out=np.zeros_like(mean), where=norm > 0.0), dtype=np.float64)


def unseen_spots(
    alpha: NDArray[np.floating],
    seen: NDArray[np.floating],
    count: NDArray[np.integer],
    *,
    directions: FloatArray,
    energy: FloatArray,
    hidden: Callable[[FloatArray], NDArray[np.bool_]],
    reach: int = 3,
    min_neighbours: int = 8,
) -> UnseenLight:
    """Infer the light of mirror points that went where the stage does not see (module docstring).

    Parameters
    ----------
    alpha : ndarray, shape (R, C)
        The matte, NaN where unknown.
    seen : ndarray, shape (R, C, 3)
        Each point's field energy, ``sum F dOmega`` over the measured pixels, per channel.
    count : ndarray of int, shape (R, C)
        Compact spots per point.
    directions : ndarray, shape (R, C, S, 3)
        Unit wall directions of the spots' centroids.
    energy : ndarray, shape (R, C, S, 3)
        The spots' energies.
    hidden : callable
        ``hidden(directions (M, 3)) -> (M,) bool``: True where the stage cannot see a spot in that
        direction whole.
    """
    rows, cols = alpha.shape
    a = np.asarray(alpha, dtype=np.float64)
    covered = ~(a < COVERED)  # NaN (unknown) counts as covered, as relighting counts it
    total = np.asarray(seen, dtype=np.float64)
    level = total.mean(axis=-1)
    used = np.arange(energy.shape[2])[None, None, :] < np.asarray(count)[..., None]
    in_spots = np.where(used, energy.mean(axis=-1), 0.0).sum(axis=-1)
    mirror = covered & (np.asarray(count) > 0) & (in_spots >= SPOT_SHARE * level) & (level > 0.0)
    towards = spot_directions(directions, energy, count)
    lost = np.zeros((rows, cols, 3))
    out_direction = np.zeros((rows, cols, 3))
    filled = np.zeros((rows, cols), dtype=bool)
    for r, c in zip(*np.nonzero(covered), strict=True):
        r0, r1 = max(r - reach, 0), min(r + reach + 1, rows)
        c0, c1 = max(c - reach, 0), min(c + reach + 1, cols)
        near = mirror[r0:r1, c0:c1].copy()
        near[r - r0, c - c0] = False
        if np.count_nonzero(near) < min_neighbours:
            continue
        local = float(np.percentile(level[r0:r1, c0:c1][near], 75))
        if not level[r, c] < DEFICIT * local:
            continue
        whole = near & (level[r0:r1, c0:c1] >= WHOLE * local)
        if np.count_nonzero(whole) < min_neighbours:
            continue
        dr, dc = (g[whole].astype(np.float64) for g in np.mgrid[r0 - r : r1 - r, c0 - c : c1 - c])
        w = 1.0 / (dr**2 + dc**2)
        design = np.stack([np.ones_like(dr), dr, dc], axis=1) * np.sqrt(w)[:, None]
        target = towards[r0:r1, c0:c1][whole] * np.sqrt(w)[:, None]
        plane = np.linalg.lstsq(design, target, rcond=None)[0]
        direction = plane[0] / np.linalg.norm(plane[0])
        if not hidden(direction[None, :])[0]:
            continue
        lost[r, c] = np.clip(np.median(total[r0:r1, c0:c1][whole], axis=0) - total[r, c], 0.0, None)
        out_direction[r, c] = direction
        filled[r, c] = True
    reflectance = np.where(filled[..., None], total + lost, 0.0)
    return UnseenLight(lost, reflectance, out_direction, filled)
