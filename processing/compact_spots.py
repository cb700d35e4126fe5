"""Compact spots in a reflectance function: where a beam's light lands in a spot a few pixels wide.

A laser ray that misses the object lights the wall in a spot the lens blurs to a pixel or two; a mirror
reflects it, and glass refracts it, into such spots too. The fisheye resolves them no better than its
pixels, so relit through the dot product they see the environment through a pixel-wide blur. This module
finds them and measures each one, so that relighting can look the environment up at full resolution in
the spot's direction instead (``processing.spot_relight``).

A spot is measured in a *window*: the pixels within ``window_px`` of its centre pixel (a fixed stencil of
integer offsets, so the same pixels can be found again at relighting time). Its *background* is the
median, per channel, of the measured pixels in a ring ``ring_px`` wide around the window: the smooth light
of the object's diffuse and glossy scattering there, which is not part of the spot. The median, not the
mean, so that a second spot in the ring does not raise it. The spot's energy is

    E_c = sum over the window of (F_c - background_c) dOmega,

the fraction of the laser power it carries (F per steradian, DESIGN "Units": a wall spot of the direct
beam integrates to 1). Its position is the centroid of the excess (of the channel mean), to a small
fraction of a pixel for a symmetric point-spread function (``laser_spot`` measured 0.003 px rms on the
virtual stage), and its shape the excess's covariance (a mirror's rim stretches the beam into a streak).

``find_compact_spots`` accepts a bright pixel as a spot only when its window holds at least
``min_energy`` of the beam, at least ``min_contrast`` times what the background alone would put there
(a glossy lobe, tens of pixels wide, is nearly as bright in its ring as at its peak and fails this), and an
rms radius of at most ``max_rms_px`` (a spot wider than that is resolved by the fisheye itself, and the dot
product relights it well). Diffuse and glossy reflectance functions therefore keep no spot, and relighting
leaves them as they are (tests/processing/test_compact_spots.py).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


@dataclass(frozen=True)
class SpotRules:
    """How spots are measured and which bright pixels count as one (pixels; energies as fractions of the
    laser power)."""

    window_px: float = 5.0
    ring_px: float = 2.0
    #: The transmitted beam's window (``beam_matte``): small, as the direct spot is the lens's own (0.58 px
    #: rms here) at a place calibration knows to 0.003 px, and glass sends the light it refracts a few
    #: pixels away, which a 5 px window would count as passed.
    matte_window_px: float = 2.5
    min_energy: float = 0.004
    min_contrast: float = 2.0
    max_rms_px: float = 1.6
    max_spots: int = 4
    #: Bright pixels tried per reflectance function, brightest first.
    candidates: int = 12


@functools.lru_cache(maxsize=8)
def stencil(radius_px: float) -> IntArray:
    """Integer offsets ``(K, 2)`` (rows, cols) within ``radius_px`` of a pixel, the centre first."""
    reach = math.floor(radius_px)
    dr, dc = np.mgrid[-reach : reach + 1, -reach : reach + 1]
    keep = dr**2 + dc**2 <= radius_px**2 + 1e-9
    offsets = np.stack([dr[keep], dc[keep]], axis=1)
    order = np.argsort(offsets[:, 0] ** 2 + offsets[:, 1] ** 2, kind="stable")
    out = np.ascontiguousarray(offsets[order], dtype=np.intp)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=8)
def ring_stencil(window_px: float, ring_px: float) -> IntArray:
    """Integer offsets ``(K, 2)`` beyond ``window_px`` and within ``window_px + ring_px``."""
    outer = stencil(window_px + ring_px)
    inside = outer[:, 0] ** 2 + outer[:, 1] ** 2 <= window_px**2 + 1e-9
    out = np.ascontiguousarray(outer[~inside])
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class SpotImage:
    """One reflectance function as an image, with what a window needs to know about each pixel.

    Attributes
    ----------
    values : ndarray, shape (H, W, 3)
        Reflectance, 1/sr; 0 where not measured.
    solid_angle : ndarray, shape (H, W)
        Steradians of each pixel.
    measured : ndarray of bool, shape (H, W)
        The pixel sees wall only (in the circle, no port, not hidden by the object).
    """

    values: NDArray[np.floating]
    solid_angle: FloatArray
    measured: NDArray[np.bool_]


@dataclass(frozen=True)
class WindowMeasure:
    """A window's spot: energy and background per channel (3,), centroid (row, col; pixels, continuous
    coordinates with pixel centres at +0.5), covariance of the excess (2, 2) in px^2 (rows, cols), its rms
    radius per axis ``sqrt(trace / 2)``, and the share of the window's pixels that are measured."""

    energy: FloatArray
    background: FloatArray
    position: FloatArray
    covariance: FloatArray
    rms_px: float
    measured_share: float


def _gather(image: SpotImage, centre: tuple[int, int], offsets: IntArray) -> tuple[IntArray, IntArray]:
    """Rows and cols of ``centre + offsets`` that lie in the image and are measured."""
    h, w = image.measured.shape
    rows = centre[0] + offsets[:, 0]
    cols = centre[1] + offsets[:, 1]
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    rows, cols = rows[inside], cols[inside]
    seen = image.measured[rows, cols]
    return rows[seen], cols[seen]


def measure_window(
    image: SpotImage, centre: tuple[int, int], rules: SpotRules, *, window_px: float | None = None
) -> WindowMeasure:
    """The spot in the window about pixel ``centre`` (row, col), ``window_px`` (default
    ``rules.window_px``) in radius; see the module docstring."""
    radius = rules.window_px if window_px is None else window_px
    offsets = stencil(radius)
    rows, cols = _gather(image, centre, offsets)
    ring_rows, ring_cols = _gather(image, centre, ring_stencil(radius, rules.ring_px))
    values = np.asarray(image.values[rows, cols], dtype=np.float64)
    if ring_rows.size:
        background = np.median(np.asarray(image.values[ring_rows, ring_cols], dtype=np.float64), axis=0)
    else:
        background = np.zeros(3)
    omega = image.solid_angle[rows, cols]
    excess = (values - background) * omega[:, None]
    energy = excess.sum(axis=0)
    weight = excess.mean(axis=1)
    total = float(weight.sum())
    if rows.size and total > 0.0:
        at = np.stack([rows + 0.5, cols + 0.5], axis=1)
        position = (weight[:, None] * at).sum(axis=0) / total
        step = at - position
        covariance = np.einsum("k,ki,kj->ij", weight, step, step) / total
        rms = math.sqrt(max(float(np.trace(covariance)), 0.0) / 2.0)
    else:
        position = np.array([centre[0] + 0.5, centre[1] + 0.5])
        covariance, rms = np.full((2, 2), np.inf), math.inf
    return WindowMeasure(energy, background, position, covariance, rms, rows.size / offsets.shape[0])


@dataclass(frozen=True)
class CompactSpot:
    """One accepted spot: its window's centre pixel (row, col), and what ``measure_window`` found."""

    centre: tuple[int, int]
    measure: WindowMeasure


def find_compact_spots(
    image: SpotImage, rules: SpotRules, *, exclude: tuple[int, int] | None = None
) -> list[CompactSpot]:
    """The compact spots of one reflectance function, brightest first, at most ``rules.max_spots``.

    ``exclude``: a centre pixel (the expected place of the directly transmitted beam, which the matte
    measures): no spot is taken whose window overlaps its window. Only local maxima among the brightest
    pixels are tried, and only those bright enough to be the peak of a spot the rules would accept: a
    Gaussian spot of ``min_energy`` and rms ``max_rms_px`` puts ``min_energy / (2 pi max_rms_px^2)`` of
    the beam in its peak pixel.
    """
    luminance = np.where(image.measured, np.asarray(image.values, dtype=np.float64).mean(axis=2), 0.0)
    flat = luminance.ravel()
    tried = min(4 * rules.candidates, flat.size)
    top = np.argpartition(flat, flat.size - tried)[flat.size - tried :]
    top = top[np.argsort(flat[top])[::-1]]
    peak_floor = rules.min_energy / (2.0 * math.pi * rules.max_rms_px**2)
    omega = image.solid_angle.ravel()
    w = luminance.shape[1]
    taken: list[CompactSpot] = []
    apart = 2.0 * rules.window_px
    measured_windows = 0
    for index in top:
        value = float(flat[index])
        if value <= 0.0 or measured_windows == rules.candidates:
            break
        if value * float(omega[index]) < peak_floor:
            continue
        row, col = divmod(int(index), w)
        if value < float(luminance[max(row - 1, 0) : row + 2, max(col - 1, 0) : col + 2].max()):
            continue  # not a local maximum
        centre = (row, col)
        blocked = [s.centre for s in taken] + ([exclude] if exclude is not None else [])
        if any(math.hypot(centre[0] - b[0], centre[1] - b[1]) <= apart for b in blocked):
            continue
        measured_windows += 1
        m = measure_window(image, centre, rules)
        energy = float(m.energy.mean())
        floor = float(np.mean(m.background)) * float(omega[index] * stencil(rules.window_px).shape[0])
        if energy < rules.min_energy or energy < rules.min_contrast * max(floor, 0.0):
            continue
        if not m.rms_px <= rules.max_rms_px:
            continue
        taken.append(CompactSpot(centre, m))
        if len(taken) == rules.max_spots:
            break
    return taken
