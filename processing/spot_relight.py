"""Relighting compact spots at the environment's full resolution instead of the fisheye's.

The dot product ``sum_n F[p, n] L[n] dOmega[n]`` sees the environment through the fisheye's texels: a
spot a pixel wide (the transmitted beam, a mirror's reflection) picks up the environment averaged over a
pixel or two. For each spot that ``compact_spots`` measured, ``window_light`` is what its window
contributed to that sum (its excess over the ring's median, the part ``E`` came from), and relighting
swaps it for ``E`` times the environment looked up at full resolution in the spot's direction, filtered by
a Gaussian of the spot's own measured shape (``footprint_radiance``): the beam's footprint after the
mirror or glass, not the camera's pixel. The ring's median light in the window stays in the dot product,
so the smooth light under a spot is untouched, and a reflectance function without spots is relit exactly
as before.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from . import fisheye
from .compact_spots import stencil
from .fisheye import FisheyeCalibration

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
#: ``radiance(directions (M, 3)) -> (M, 3)``: an environment at its own resolution.
Radiance = Callable[[FloatArray], FloatArray]

#: Directions a filtered look-up averages. A footprint that a sharp edge (the sun's) cuts needs many:
#: 24 in three rings put an edge's share up to 0.066 off the Gaussian's, and the sun-and-sky map's glints
#: 9-16 % off; 256 on a sunflower, 0.012 (tests/processing/test_spot_relight.py).
FILTER_SAMPLES = 256
GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


def texel_index(
    height: int, width: int, texels: NDArray[np.integer], measured: NDArray[np.bool_]
) -> IntArray:
    """(H, W): each measured pixel's position among the field's ``texels`` (N, 2), -1 elsewhere."""
    index = np.full((height, width), -1, dtype=np.intp)
    keep = np.asarray(measured, dtype=bool)
    index[texels[keep, 0], texels[keep, 1]] = np.nonzero(keep)[0]
    return index


def window_texels(index: IntArray, centres: NDArray[np.integer], window_px: float) -> IntArray:
    """Field texels ``(..., K)`` of the windows about ``centres`` ``(..., 2)`` (row, col); -1 where a
    window's pixel is off the image or not measured (as ``compact_spots.measure_window`` skipped it)."""
    offsets = stencil(window_px)
    h, w = index.shape
    rows = np.asarray(centres[..., 0], dtype=np.intp)[..., None] + offsets[:, 0]
    cols = np.asarray(centres[..., 1], dtype=np.intp)[..., None] + offsets[:, 1]
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    return np.where(inside, index[np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1)], -1)


def window_light(
    field: NDArray[np.floating],
    lighting: FloatArray,
    windows: IntArray,
    background: NDArray[np.floating],
) -> FloatArray:
    """What each window's excess added to the dot product, ``(E, P, S, 3)``.

    Parameters
    ----------
    field : ndarray, shape (P, N, 3)
        Reflectance functions, 1/sr.
    lighting : ndarray, shape (E, N, 3)
        ``L dOmega`` of each environment over the texels.
    windows : ndarray of int, shape (P, S, K)
        Each window's texels (``window_texels``), -1 for none.
    background : ndarray, shape (P, S, 3)
        Each window's ring median, 1/sr.
    """
    seen = windows >= 0
    safe = np.where(seen, windows, 0)
    p = np.arange(field.shape[0])[:, None, None]
    values = np.asarray(field[p, safe], dtype=np.float64)  # (P, S, K, 3)
    excess = np.where(seen[..., None], values - np.asarray(background, dtype=np.float64)[:, :, None, :], 0.0)
    return np.asarray(np.einsum("pskc,epskc->epsc", excess, lighting[:, safe]))


@functools.lru_cache(maxsize=1)
def _unit_gaussian(count: int) -> FloatArray:
    """(count, 2) offsets of a 2-D unit Gaussian: a sunflower (each point the golden angle on from the
    last) at radii from the Rayleigh distribution's inverse CDF at stratified levels, as the beam's own
    rays are laid out; then centred and whitened, so the mean is exactly 0 (a linear environment is
    looked up at the centre) and the covariance exactly the identity."""
    index = np.arange(count)
    radius = np.sqrt(-2.0 * np.log1p(-(index + 0.5) / count))  # Rayleigh of sigma 1
    angle = index * GOLDEN_ANGLE
    out = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
    out -= out.mean(axis=0)
    values, vectors = np.linalg.eigh(out.T @ out / count)
    out = np.asarray(out @ (vectors / np.sqrt(values)) @ vectors.T, dtype=np.float64)
    out.flags.writeable = False
    return out


def footprint_radiance(
    radiance: Radiance, calib: FisheyeCalibration, positions: FloatArray, spread: FloatArray
) -> FloatArray:
    """Mean radiance ``(M, 3)`` over each spot's footprint on the wall: a Gaussian in the fisheye's pixel
    coordinates about ``positions`` ``(M, 2)`` (row, col; continuous) of covariance ``spread`` ``(M, 3)``
    (rr, rc, cc; px^2), each sample looked up in the direction of its wall point. Zero spread is the
    plain look-up at the position's direction. The pixel grid carries the fisheye's own mapping, so an
    elongated spot (a mirror's rim stretches the beam into a streak) is looked up along its streak."""
    p = np.asarray(positions, dtype=np.float64)
    if p.shape[0] == 0:
        return np.zeros((0, 3))
    s = np.asarray(spread, dtype=np.float64)
    cov = np.stack([np.stack([s[:, 0], s[:, 1]], -1), np.stack([s[:, 1], s[:, 2]], -1)], -2)
    values, vectors = np.linalg.eigh(cov)
    root = vectors * np.sqrt(np.clip(values, 0.0, None))[:, None, :]  # root @ root.T == cov
    g = _unit_gaussian(FILTER_SAMPLES)
    samples = p[:, None, :] + np.einsum("mij,kj->mki", root, g)
    directions = fisheye.pixel_to_direction(calib, samples[..., 0], samples[..., 1]).reshape(-1, 3)
    looked = np.asarray(radiance(directions), dtype=np.float64)
    return np.asarray(looked.reshape(p.shape[0], FILTER_SAMPLES, 3).mean(axis=1))
