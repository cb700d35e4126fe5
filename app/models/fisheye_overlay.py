"""What the fisheye monitor draws over a camera frame, as plain numpy: no Qt here.

Everything is in continuous image coordinates (``processing.fisheye``): pixel ``(i, j)`` spans
``[i, i + 1) x [j, j + 1)`` in (row, col), its centre at ``(i + 0.5, j + 0.5)``. A pixel's lighting
direction ``p`` (unit, world frame) has elevation ``asin(p_z)`` and azimuth ``atan2(p_y, p_x)``, in degrees;
azimuth 0 is +x, the laser port's side. The image centre sees the nadir (elevation -90), the circle
``r = sqrt(2) sin(22.5 deg)`` (normalised, ideal lens) the horizon, and the whole rim the zenith, where the
camera port is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray

from dualstage.instrument.calibration import Calibration
from dualstage.processing.fisheye import (
    FisheyeCalibration,
    Port,
    camera_ray_to_normalized,
    normalized_to_pixel,
    object_mask,
    pixel_to_direction,
    port_mask,
)

GridKind = Literal["azimuth", "elevation", "horizon"]

#: RGBA tints of ``overlay_rgba``: the object's silhouette and the black ports.
OBJECT_TINT = (70, 130, 255, 70)
PORT_TINT = (255, 150, 0, 120)


@dataclass(frozen=True, eq=False)
class GridLine:
    """One line of constant azimuth or elevation, as a polyline in image pixels.

    ``rows`` and ``cols`` are float arrays of one shape ``(samples,)``, continuous pixel coordinates; NaN
    marks a break where the line leaves the image rectangle (the circle may be larger than the sensor).
    Lines never leave the image circle: every direction has a pixel inside it.
    """

    kind: GridKind
    value_deg: float
    rows: NDArray[np.float64]
    cols: NDArray[np.float64]


class PortMarker(NamedTuple):
    """Where to draw a port's label: ``name`` at continuous pixel ``(row, col)``."""

    name: str
    row: float
    col: float


def _lighting_to_pixel(
    calib: FisheyeCalibration, azimuth_deg: NDArray[np.float64], elevation_deg: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pixels of lighting directions given by azimuth and elevation (degrees, broadcast together).

    Goes through the camera ray rather than ``direction_to_pixel``: the ray at ``phi = (elevation + 90) / 2``
    with the same azimuth is exact up to the zenith, where ``direction_to_pixel`` must pick one rim point.
    """
    phi = np.radians(np.asarray(elevation_deg, dtype=np.float64) + 90.0) / 2.0
    psi = np.radians(np.asarray(azimuth_deg, dtype=np.float64))
    phi, psi = np.broadcast_arrays(phi, psi)
    omega = np.stack([np.sin(phi) * np.cos(psi), np.sin(phi) * np.sin(psi), -np.cos(phi)], axis=-1)
    return normalized_to_pixel(calib, *camera_ray_to_normalized(calib, omega))


def _broken_at_border(
    calib: FisheyeCalibration, rows: NDArray[np.float64], cols: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    outside = (rows < 0) | (rows > calib.height) | (cols < 0) | (cols > calib.width)
    rows, cols = rows.copy(), cols.copy()
    rows[outside] = np.nan
    cols[outside] = np.nan
    rows.flags.writeable = False
    cols.flags.writeable = False
    return rows, cols


def direction_grid(
    calib: FisheyeCalibration,
    *,
    azimuth_step_deg: float = 30.0,
    elevation_step_deg: float = 30.0,
    samples: int = 181,
) -> list[GridLine]:
    """Lines of constant azimuth (nadir to zenith) and elevation (full circles), in image pixels.

    Azimuths ``0, step, ...`` below 360 degrees; elevations every ``elevation_step_deg`` strictly between -90
    and 90, the one at 0 with kind ``"horizon"`` (it is always drawn, whatever the step divides).
    Each line has ``samples`` points (closed circles repeat their first point).
    """
    if not azimuth_step_deg > 0 or not elevation_step_deg > 0:
        raise ValueError("grid steps must be positive degrees")
    if samples < 2:
        raise ValueError(f"a grid line needs at least 2 samples, got {samples}")
    lines: list[GridLine] = []
    elevations = np.linspace(-90.0, 90.0, samples)
    for azimuth in np.arange(0.0, 360.0 - 1e-9, azimuth_step_deg):
        rows, cols = _lighting_to_pixel(calib, np.full(samples, azimuth), elevations)
        lines.append(GridLine("azimuth", float(azimuth), *_broken_at_border(calib, rows, cols)))
    azimuths = np.linspace(0.0, 360.0, samples)
    steps = math.floor((90.0 - 1e-9) / elevation_step_deg)
    for elevation in sorted({k * elevation_step_deg for k in range(-steps, steps + 1)} | {0.0}):
        rows, cols = _lighting_to_pixel(calib, azimuths, np.full(samples, elevation))
        kind: GridKind = "horizon" if elevation == 0 else "elevation"
        lines.append(GridLine(kind, float(elevation), *_broken_at_border(calib, rows, cols)))
    return lines


def port_markers(calibration: Calibration) -> list[PortMarker]:
    """Label positions of every port the calibration declares, plus the camera port if it declares none.

    A port centred off the zenith is marked at its centre's pixel. The zenith (the camera port at the top
    pole) has no single pixel: the whole rim sees it. Its marker goes on the rim at the top of the image
    (12 o'clock on screen), which is one true pixel of the zenith and leaves the label room; the port's extent
    is the rim annulus that ``overlay_rgba`` tints.
    """
    fisheye = calibration.fisheye_calibration()
    declared = [(p.name, np.asarray(p.direction, dtype=np.float64)) for p in calibration.sphere.ports]
    if not any(name == "camera" for name, _ in declared):
        declared.append(("camera", np.array([0.0, 0.0, 1.0])))
    markers = []
    for name, direction in declared:
        unit = direction / np.linalg.norm(direction)
        if unit[2] > 1.0 - 1e-12:
            markers.append(PortMarker(name, fisheye.cy - fisheye.radius, fisheye.cx))
        else:
            row, col = _lighting_to_pixel(fisheye, *direction_angles(unit))
            markers.append(PortMarker(name, float(row), float(col)))
    return markers


def direction_angles(directions: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Azimuth in [0, 360) and elevation in [-90, 90] degrees of directions ``(..., 3)`` (need not be unit).

    Elevation is ``atan2(p_z, hypot(p_x, p_y))``, which equals ``asin(p_z)`` for a unit vector and stays
    accurate next to the poles, where ``asin`` loses half the digits.
    """
    d = np.asarray(directions, dtype=np.float64)
    azimuth = np.degrees(np.arctan2(d[..., 1], d[..., 0])) % 360.0
    azimuth = np.where(azimuth >= 360.0, 0.0, azimuth)  # -tiny % 360 rounds to 360
    elevation = np.degrees(np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1])))
    return azimuth, elevation


def pixel_direction_readout(calib: FisheyeCalibration, row: float, col: float) -> tuple[float, float] | None:
    """``(azimuth_deg, elevation_deg)`` of the lighting direction at continuous pixel ``(row, col)``.

    None outside the image circle (no wall is seen there).
    """
    direction = pixel_to_direction(calib, row, col)
    if not np.all(np.isfinite(direction)):
        return None
    azimuth, elevation = direction_angles(direction)
    return float(azimuth), float(elevation)


def overlay_rgba(
    calib: FisheyeCalibration, ports: tuple[Port, ...] | list[Port], object_radius: float
) -> NDArray[np.uint8]:
    """Semi-transparent tints, shape ``(height, width, 4)`` uint8 RGBA, transparent elsewhere.

    ``OBJECT_TINT`` where the object (a ball of ``object_radius`` sphere radii) hides the wall, ``PORT_TINT``
    where a port's hole is seen; the object wins where both apply, since it hides the wall behind it
    (the stand port at the nadir).
    Costs about a third of a second (per-pixel solid angles): compute it once per calibration.
    """
    rgba = np.zeros((calib.height, calib.width, 4), dtype=np.uint8)
    if ports:
        rgba[port_mask(calib, ports)] = PORT_TINT
    rgba[object_mask(calib, object_radius)] = OBJECT_TINT
    return rgba
