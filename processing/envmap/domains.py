"""Target domains of resampling: a pixel grid with a direction and a solid-angle density at every point.

A resampler only needs, for the grid it fills, where each sub-pixel point looks and how many steradians
it stands for; :class:`Domain` bundles that for an environment-map layout (:func:`layout_domain`) or for the
fisheye camera's view of the sphere (:func:`fisheye_domain`), so one gather serves both.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .. import fisheye
from . import layouts

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Domain:
    """A grid of ``shape`` = ``(height, width)`` pixels covering the sphere of directions.

    Attributes
    ----------
    shape : tuple of int
        ``(height, width)`` in pixels.
    directions : callable
        ``(rows, cols) -> (..., 3)`` unit world directions at continuous pixel coordinates;
        NaN off the domain.
    density : callable
        ``(rows, cols) -> (...)`` steradians per unit pixel area there; 0 off the domain.
    solid_angles : ndarray, shape (height, width)
        Steradians of each pixel: the measure in which the energy ``sum(L * solid_angles)`` is kept.
    """

    shape: tuple[int, int]
    directions: Callable[[FloatArray, FloatArray], FloatArray]
    density: Callable[[FloatArray, FloatArray], FloatArray]
    solid_angles: FloatArray


def layout_domain(layout: str, shape: tuple[int, int]) -> Domain:
    """The pixels of an environment map of ``layout`` and ``shape`` ``(height, width)``."""
    layouts.layout_size(layout, shape)
    return Domain(
        shape=(int(shape[0]), int(shape[1])),
        directions=lambda r, c: layouts.pixel_to_direction(layout, shape, r, c),
        density=lambda r, c: layouts.solid_angle_density(layout, shape, r, c),
        solid_angles=layouts.solid_angle_map(layout, shape),
    )


def fisheye_domain(calib: fisheye.FisheyeCalibration) -> Domain:
    """The fisheye camera's pixels, each standing for the patch of sphere wall (lighting directions) it sees.

    The energy measure is :func:`dualstage.processing.fisheye.solid_angle_map`, the ``dOmega_p`` relighting
    sums with.
    """
    pixel_area = 1.0 / (calib.radius * calib.radius)

    def density(rows: FloatArray, cols: FloatArray) -> FloatArray:
        u, v = fisheye.pixel_to_normalized(calib, rows, cols)
        return np.asarray(fisheye.solid_angle_density(calib, u, v) * pixel_area)

    return Domain(
        shape=(calib.height, calib.width),
        directions=lambda r, c: fisheye.pixel_to_direction(calib, r, c),
        density=density,
        solid_angles=fisheye.solid_angle_map(calib),
    )
