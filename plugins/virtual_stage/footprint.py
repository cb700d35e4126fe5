"""The laser beam's footprint on the scene: what each of its rays meets first, and the share it covers.

A scan point's beam is ``beam_rays`` about its ray (the Gaussian profile, 1/e^2 radius half the beam's
diameter, and its divergence), each ray carrying an equal share of the power. Its **coverage** is the share
of the power whose first hit is an object (0: the whole beam reaches the wall directly; 1: the object takes
all of it; a glass object that only displaces the beam counts as covering it). ``FOOTPRINT_SAMPLES`` rays
resolve an edge to about 0.01 beam width: on the beam's sunflower pattern a straight edge's covered share
is within ``N ** (-2/3)`` of the Gaussian's (worst case over offsets and edge angles, measured 0.0072 at
1024 rays, 0.018 at 256).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .beam import beam_rays
from .config import StageConfig
from .scenes import Scene

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

#: Rays per beam for the truth's coverage and its full-resolution render (at least ``laser.beam_samples``).
FOOTPRINT_SAMPLES = 1024

#: Scan points whose beams are bundled at once (bounds the memory: 64 x 1024 rays).
BLOCK = 64


def beam_bundle(
    config: StageConfig, origin: FloatArray, direction: FloatArray, count: int
) -> tuple[FloatArray, FloatArray]:
    """The stage's laser beam about one ray (3,) as ``count`` rays: origins and directions (count, 3), in
    sphere radii; ``count = 1`` is the axis alone."""
    laser = config.laser
    return beam_rays(
        origin,
        direction,
        radius=0.5 * laser.beam_diameter_m / config.sphere.radius_m,
        divergence=laser.divergence_mrad * 1e-3,
        count=count,
    )


def first_objects(scene: Scene, origins: FloatArray, directions: FloatArray) -> IntArray:
    """Index into ``scene.objects`` of the first object each ray (M, 3) meets, or -1 where it meets none."""
    if not scene.objects:
        return np.full(origins.shape[0], -1, dtype=np.intp)
    d = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    distances = np.stack([obj.shape.intersect(origins, d) for obj in scene.objects])
    nearest = np.argmin(distances, axis=0)
    hit = np.isfinite(distances[nearest, np.arange(origins.shape[0])])
    return np.where(hit, nearest, -1).astype(np.intp)


def beam_first_objects(
    config: StageConfig, scene: Scene, origins: FloatArray, directions: FloatArray, count: int
) -> tuple[FloatArray, FloatArray, IntArray]:
    """The beams about rays (P, 3): origins, directions (P, count, 3) and each ray's first object (P, count)
    (-1: none)."""
    p = origins.shape[0]
    bo = np.empty((p, count, 3))
    bd = np.empty((p, count, 3))
    for i in range(p):
        bo[i], bd[i] = beam_bundle(config, origins[i], directions[i], count)
    first = first_objects(scene, bo.reshape(-1, 3), bd.reshape(-1, 3)).reshape(p, count)
    return bo, bd, first


def coverage(
    config: StageConfig, scene: Scene, origins: FloatArray, directions: FloatArray, *, count: int
) -> FloatArray:
    """Covered share (P,) of the beams about rays (P, 3): 0..1, in steps of ``1 / count``."""
    out = np.zeros(origins.shape[0])
    for start in range(0, origins.shape[0], BLOCK):
        block = slice(start, start + BLOCK)
        _, _, first = beam_first_objects(config, scene, origins[block], directions[block], count)
        out[block] = np.mean(first >= 0, axis=1)
    return out
