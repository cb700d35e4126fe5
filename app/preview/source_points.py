"""Where a sun falls: the map's compact bright sources as points, marking the texels that hold one.

The lighting pass averages the environment over each fisheye texel with 2 x 2 cells and integrates again,
finer, where the cells disagree. A sun smaller than a texel needs the fine integral (24 x 24 cells: its
share of each texel it touches is the whole image of a mirror ball, and 8 x 8 was 1.35 % off), but an edge
(a softbox, the horizon) does not, and the horizon alone is a ring of hundreds of texels: with 24 x 24
wherever the cells disagreed the lighting pass took 18-22 ms under the sun and sky and 37 ms under the
studio on llvmpipe at 256 px, against 12-16 and 15 ms with 8 x 8 at the edges (docs/preview.md).

So the sources are found once per map (``source_pixels``: the pixels of
``processing.envmap.compact_sources.compact_source_texels``, grown over the bright pixels connected to
them) and sent up as points (``source_points``) spread over each pixel's bilinear footprint (the look-ups
read the map bilinearly). Every frame ``source_mark.vert`` rotates and projects them through the fisheye
model and marks their texels and the texels round them; marked texels get the fine integral, the others
the coarse refinement where their cells disagree. The marks only choose the quadrature, so a missed texel
costs accuracy, never energy.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from dualstage.processing.envmap import layouts
from dualstage.processing.envmap.compact_sources import SHARE, compact_source_texels
from dualstage.processing.fisheye import (
    FisheyeCalibration,
    camera_ray_to_normalized,
    normalized_to_camera_ray,
)

#: Most source pixels sent up (the brightest in energy): a 2-degree disc of a 512-row map is 76 with its rim.
MAX_PIXELS = 4096


def latlong_pixel_solid_angles(shape: tuple[int, int]) -> NDArray[np.float64]:
    """``(H, W)`` steradians of each pixel of a lat-long map (row 0 at the zenith)."""
    h, w = shape
    edges = np.cos(np.arange(h + 1) * (np.pi / h))
    return np.repeat(((edges[:-1] - edges[1:]) * (2 * np.pi / w))[:, None], w, axis=1)


def source_pixels(image: NDArray[np.floating]) -> NDArray[np.bool_]:
    """``(H, W)`` mask of a lat-long ``image``'s (H, W, 3) compact bright sources: the pixels of
    ``compact_source_texels`` (a share of the map's energy, far brighter than a neighbour, and the
    neighbours round them) and every pixel carrying ``SHARE`` of the energy connected to one (the inside
    of a disc wider than three pixels); the ``MAX_PIXELS`` brightest in energy when there are more."""
    radiance = np.asarray(image, dtype=np.float64)
    omega = latlong_pixel_solid_angles(radiance.shape[:2])
    mask = compact_source_texels(radiance, omega)
    if not mask.any():
        return mask
    energy = radiance.max(axis=-1) * omega
    bright = (energy >= SHARE * energy.sum()).astype(np.uint8)
    _, labels = cv2.connectedComponents(bright, connectivity=8)
    touched = np.unique(labels[mask & (bright > 0)])
    mask |= np.isin(labels, touched[touched > 0])
    if mask.sum() > MAX_PIXELS:
        keep = np.argsort(np.where(mask, energy, -1.0), axis=None)[-MAX_PIXELS:]
        mask = np.zeros_like(mask)
        mask.flat[keep] = True
    return mask


def source_points(image: NDArray[np.floating], spacing: float) -> NDArray[np.float32]:
    """``(K, 3)`` float32 unit directions, in the map's own frame (before any rotation), covering the
    footprint of each pixel of ``source_pixels``: the two pixels round its centre that its bilinear weights
    reach (rows clamped at the poles, columns wrapped), on a grid at most ``spacing`` radians apart along
    the rows (the renderer gives a texel's width, and marks the texels round each point too)."""
    h, w = np.asarray(image).shape[:2]
    rows, cols = np.nonzero(source_pixels(image))
    steps = np.linspace(-1.0, 1.0, max(3, math.ceil(2 * math.pi / h / spacing) + 1))
    sub_r = np.clip(rows[:, None] + 0.5 + np.repeat(steps, steps.size)[None], 0.0, h).reshape(-1)
    sub_c = np.mod(cols[:, None] + 0.5 + np.tile(steps, steps.size)[None], w).reshape(-1)
    return layouts.pixel_to_direction(layouts.LATLONG, (h, w), sub_r, sub_c).astype(np.float32)


def inverse_lens_profile(calib: FisheyeCalibration, samples: int = 4096) -> tuple[NDArray[np.float32], float]:
    """``(r, phi_max)``: the normalised image radius ``r`` (samples + 1,) float32 of the camera ray at
    ``phi = k / samples * phi_max`` from the optical axis, ``phi_max`` that of the image circle's rim
    (``processing.fisheye``'s lens model inverted, for ``source_mark.vert``)."""
    edge = normalized_to_camera_ray(calib, np.array([1.0]), np.array([0.0]))[0]
    phi_max = float(np.arccos(np.clip(-edge[2], -1.0, 1.0)))
    phi = np.linspace(0.0, phi_max, samples + 1)
    rays = np.column_stack([np.sin(phi), np.zeros_like(phi), -np.cos(phi)])
    u, v = camera_ray_to_normalized(calib, rays)
    return np.hypot(u, v).astype(np.float32), phi_max
