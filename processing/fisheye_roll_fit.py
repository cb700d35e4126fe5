"""The fisheye camera's roll from ports at known world directions off the optical axis (the laser port).

Each port's dark blob is found at the image radius its direction implies; its azimuth about the fitted
centre against the port's world azimuth gives the roll (``psi = atan2(v, u) + roll``, docs/conventions.md).
Continuous pixel coordinates put the centre of pixel ``(i, j)`` at ``(row, col) = (i + 0.5, j + 0.5)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import ndimage

from . import fisheye
from .errors import InputError
from .fisheye import FisheyeCalibration, Port
from .fisheye_fit import CircleFit, FloatArray, summed_channels


@dataclass(frozen=True)
class PortSighting:
    """Where one port's dark blob was seen, continuous pixel coordinates.

    Attributes
    ----------
    name : str
        The port's name.
    row, col : float
        Darkness-weighted centroid of the blob, pixels.
    roll_deg : float
        The roll this port alone gives, degrees.
    radial_offset_px : float
        Observed minus predicted image radius of the centroid, pixels (from the given circle and radial
        correction): a check of the radius and the lens model, not used for the roll.
    pixels : int
        Pixels in the blob (darker than half the wall around it).
    expected_pixels : float
        The blob's area the model predicts, px^2.
    """

    name: str
    row: float
    col: float
    roll_deg: float
    radial_offset_px: float
    pixels: int
    expected_pixels: float


@dataclass(frozen=True)
class RollFit:
    """The camera roll from ports at known directions.

    Attributes
    ----------
    roll_deg : float
        Roll about the optical axis, degrees (``psi = atan2(v, u) + roll``).
    residual_deg : float
        Rms spread of the single-port rolls about ``roll_deg``, degrees (0 with one usable port).
    sightings : tuple of PortSighting
        One per port used.
    """

    roll_deg: float
    residual_deg: float
    sightings: tuple[PortSighting, ...]

    @property
    def roll(self) -> float:
        """Roll in radians, as ``FisheyeCalibration.roll`` takes it."""
        return math.radians(self.roll_deg)


def _port_image(calib: FisheyeCalibration, port: Port, size: float) -> tuple[float, float]:
    """Image radius of the port's centroid (pixels) and its area (px^2), from 0.2 px sub-samples."""
    row, col = fisheye.direction_to_pixel(calib, np.asarray(port.direction))
    offsets = np.arange(-size, size, 0.2) + 0.1
    rows, cols = np.meshgrid(float(row) + offsets, float(col) + offsets, indexing="ij")
    dirs = fisheye.pixel_to_direction(calib, rows, cols)
    with np.errstate(invalid="ignore"):
        inside = dirs @ np.asarray(port.direction) >= math.cos(port.half_angle)
    radius = math.hypot(cols[inside].mean() - calib.cx, rows[inside].mean() - calib.cy)
    return radius, 0.04 * float(inside.sum())


def _sight(gray: FloatArray, circle: CircleFit, port: Port, radial: tuple[float, ...]) -> PortSighting:
    """Find ``port``'s blob in the annulus where it must lie whatever the roll, and measure its azimuth."""
    calib0 = circle.calibration(radial=radial)  # roll only turns the image about the centre
    d = np.asarray(port.direction)
    polar = math.acos(d[2])
    meridian = [(math.sin(a), 0.0, math.cos(a)) for a in (polar - port.half_angle, polar + port.half_angle)]
    prow, pcol = fisheye.direction_to_pixel(calib0, np.array(meridian))
    radii = np.hypot(pcol - circle.cx, circle.cy - prow)
    size = float(np.ptp(radii)) + 2 * port.half_angle * float(radii.max()) / math.sin(polar) + 2.0
    expected_radius, expected_area = _port_image(calib0, port, size)
    margin = 3.0 + 0.02 * circle.radius  # room for errors of the radius and the lens model
    rows, cols = np.mgrid[0 : gray.shape[0], 0 : gray.shape[1]] + 0.5
    r = np.hypot(cols - circle.cx, rows - circle.cy)
    annulus = (r > radii.min() - margin) & (r < radii.max() + margin)
    level = float(np.median(gray[annulus]))
    labels, count = ndimage.label(annulus & (gray < 0.5 * level))
    sizes = ndimage.sum_labels(np.ones_like(gray), labels, np.arange(1, count + 1)) if count else [0.0]
    blob = labels == 1 + int(np.argmax(sizes))
    if level <= 0 or not 0.5 < np.max(sizes) / expected_area < 2.0:
        raise InputError(
            f"port {port.name!r}: no dark blob of about {expected_area:.0f} px at image radius "
            f"{expected_radius:.1f} px (largest: {np.max(sizes):.0f} px)"
        )
    # Darkness weights over the blob and a 2 px ring: partly covered pixels count by their share.
    region = ndimage.binary_dilation(blob, iterations=2) & annulus
    weight = np.clip(1.0 - gray[region] / level, 0.0, 1.0)
    row = float(np.sum(weight * rows[region]) / weight.sum())
    col = float(np.sum(weight * cols[region]) / weight.sum())
    roll = math.atan2(d[1], d[0]) - math.atan2(circle.cy - row, col - circle.cx)
    offset = math.hypot(col - circle.cx, row - circle.cy) - expected_radius
    return PortSighting(
        port.name,
        row,
        col,
        math.degrees(math.remainder(roll, 2 * math.pi)),
        offset,
        int(blob.sum()),
        expected_area,
    )


def fit_roll(
    image: ArrayLike, circle: CircleFit, *, ports: Sequence[Port], radial: Sequence[float] = ()
) -> RollFit:
    """The camera roll from the dark blobs of ports at known world directions (the laser port).

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
        Black-subtracted frame of the evenly lit sphere, as for ``fit_image_circle``.
    circle : CircleFit
        The fitted image circle; the roll is measured about its centre.
    ports : sequence of Port
        Ports at known directions; those within 5 degrees of the poles carry no azimuth and are skipped.
        Each port's radius in the image follows from its direction alone, so its blob is looked for in
        that annulus at every azimuth; the largest dark blob there is taken to be it.
    radial : sequence of float
        Radial correction, for the annulus and the ``radial_offset_px`` check only.

    The blob's darkness-weighted centroid lies on the radial line through the port's centre (its image is
    mirror-symmetric about it), so ``roll = world azimuth - atan2(v, u)`` of the centroid. With several
    ports the rolls are averaged with weights ``r^2`` (an azimuth error shrinks with the lever arm ``r``).
    """
    gray = summed_channels(image)
    coeffs = tuple(float(c) for c in radial)
    usable = [
        p
        for p in ports
        if math.radians(5.0) < math.acos(p.direction[2]) - p.half_angle
        and math.acos(p.direction[2]) + p.half_angle < math.radians(175.0)
    ]
    if not usable:
        raise InputError("ports: none lies off the optical axis, so none shows the roll")
    sightings = tuple(_sight(gray, circle, p, coeffs) for p in usable)
    rolls = np.radians([s.roll_deg for s in sightings])
    weights = np.array([(s.col - circle.cx) ** 2 + (s.row - circle.cy) ** 2 for s in sightings])
    mean = math.atan2(float(weights @ np.sin(rolls)), float(weights @ np.cos(rolls)))
    spread = np.remainder(rolls - mean + math.pi, 2 * math.pi) - math.pi
    return RollFit(math.degrees(mean), math.degrees(float(np.sqrt(np.mean(spread**2)))), sightings)
