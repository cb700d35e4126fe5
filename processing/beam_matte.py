"""The matte from the transmitted laser: how much of each scan point's beam the object covers.

The paper's future work (sec. 10): "a matte ... computed using no additional data by analyzing the
intensity in the expected location of the directly transmitted laser for each laser position". A laser ray
``(o, d)`` that misses the object lights the wall where it leaves the unit sphere, ``wall_exit(o, d)``; the
fisheye sees that wall point at ``expected_pixel``. Calibration scales reflectance so that an empty-sphere
wall spot integrates to 1 (DESIGN "Units"), so the energy found in the spot's window there
(``compact_spots.measure_window`` with ``matte_window_px``: the window's excess over its ring's median,
per channel) is the fraction
``T`` of the beam that passed, and

    alpha = 1 - T   (channel mean; clipped to [0, 1]),

fractional where the beam grazes an edge; within ``SNAP`` of 0 or 1 it is that (the matte's noise).
The laser is one colour and the transmitted beam is not coloured by the object, so the channels agree
up to noise and their mean is used.

Refraction displaces the transmitted spot: light that a glass object bends away from the expected place
counts as covered (alpha near 1), which is what a compositor wants of a glass object (it is in front of the
background; its own relit light carries what shows through it). A mirror reflects the beam elsewhere:
covered too. ``alpha`` is NaN (unknown) where the expected place is not measured well enough to find the
spot there: fewer than ``MIN_MEASURED_SHARE`` of its window's pixels see the wall (the spot lands in a
port, outside the image circle or on the wall the object hides from the camera).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import fisheye
from .compact_spots import SpotImage, SpotRules, WindowMeasure, measure_window
from .fisheye import FisheyeCalibration

FloatArray = NDArray[np.float64]

#: A window with fewer of its pixels measured than this cannot be trusted to hold the whole spot.
MIN_MEASURED_SHARE = 0.75
#: Coverage within this of 0 or 1 is taken as exactly that: the matte's noise (0.0056 rms on the virtual
#: stage's uncovered points, from the spot's photon and read noise and the calibration's scale) would
#: otherwise leave a faint object over every background pixel and a faint background in every covered one.
SNAP = 0.02


def wall_exit(origins: ArrayLike, directions: ArrayLike) -> FloatArray:
    """Where rays from inside (or on) the unit sphere leave it, ``(..., 3)``; directions need not be unit."""
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    b = np.einsum("...i,...i->...", o, d)
    c = np.einsum("...i,...i->...", o, o) - 1.0
    t = -b + np.sqrt(np.maximum(b * b - c, 0.0))
    return np.asarray(o + t[..., None] * d)


def expected_pixel(calib: FisheyeCalibration, origins: ArrayLike, directions: ArrayLike) -> FloatArray:
    """Continuous fisheye pixel ``(..., 2)`` (row, col; centres at +0.5) of the directly transmitted spot
    of each ray: where it meets the wall, seen from the camera (the wall point is its lighting direction)."""
    rows, cols = fisheye.direction_to_pixel(calib, wall_exit(origins, directions))
    return np.stack([np.asarray(rows, dtype=np.float64), np.asarray(cols, dtype=np.float64)], axis=-1)


def transmitted_spot(
    image: SpotImage, expected: ArrayLike, rules: SpotRules
) -> tuple[tuple[int, int], WindowMeasure]:
    """The window at the expected place ``(row, col)`` (continuous) and what it holds."""
    row, col = (float(v) for v in np.asarray(expected, dtype=np.float64))
    centre = (int(np.floor(row)), int(np.floor(col)))
    return centre, measure_window(image, centre, rules, window_px=rules.matte_window_px)


def alpha_of(measure: WindowMeasure) -> float:
    """Coverage from the transmitted window: ``1 - T`` clipped to [0, 1], NaN where it is not measured."""
    if measure.measured_share < MIN_MEASURED_SHARE:
        return float("nan")
    alpha = float(np.clip(1.0 - float(np.mean(measure.energy)), 0.0, 1.0))
    return 0.0 if alpha < SNAP else 1.0 if alpha > 1.0 - SNAP else alpha
