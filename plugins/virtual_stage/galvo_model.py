"""The virtual stage's scanner: where the configuration puts it, and which rays pass the laser port.

The mirror model itself is ``processing.laser_frame.TwoMirrorScanner``. The scanner sits ``standoff``
outside the laser port, its z' axis aimed at the sphere centre, y' toward the sphere's up (+z), then turned
by the pose error (yaw, pitch, roll about the world axes through the mirror).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from dualstage.processing.laser_frame import TwoMirrorScanner
from dualstage.processing.rotation import euler_to_matrix

from .config import GalvoConfig, SphereConfig

FloatArray = NDArray[np.float64]


def laser_port_direction(sphere: SphereConfig) -> FloatArray:
    """Unit vector from the sphere centre to the laser port (its azimuth defines +x, DESIGN)."""
    el = math.radians(sphere.laser_port_elevation_deg)
    return np.array([math.cos(el), 0.0, math.sin(el)])


def scanner_from_config(galvo: GalvoConfig, sphere: SphereConfig) -> TwoMirrorScanner:
    """The true scanner of the virtual stage: aimed at the centre from outside the port, then turned."""
    port = laser_port_direction(sphere)
    forward = -port
    up = np.array([0.0, 0.0, 1.0]) - forward[2] * forward
    up /= np.linalg.norm(up)
    x_axis = np.cross(up, forward)  # right-handed (x', y', z') with y' up, z' forward: x' = camera's left
    nominal = np.column_stack([x_axis, up, forward])
    pose = euler_to_matrix(
        math.radians(galvo.yaw_deg), math.radians(galvo.pitch_deg), math.radians(galvo.roll_deg)
    )
    separation = galvo.mirror_separation_m / sphere.radius_m
    rotation = pose @ nominal
    # At rest the y mirror's exit point sits `standoff` outside the port: put the x mirror behind it.
    exit_local = np.array([0.0, separation, 0.0])
    position = port * (1.0 + galvo.standoff) - rotation @ exit_local
    return TwoMirrorScanner(
        position=position,
        rotation=rotation,
        separation=separation,
        gain=(math.radians(galvo.gain_x_deg), math.radians(galvo.gain_y_deg)),
        offset=(math.radians(galvo.offset_x_deg), math.radians(galvo.offset_y_deg)),
        nonlinearity=(galvo.nonlinearity_x, galvo.nonlinearity_y),
    )


def enters_port(
    origins: FloatArray, directions: FloatArray, port: FloatArray, half_angle: float
) -> NDArray[np.bool_]:
    """Whether each ray from outside the sphere enters through the port cap (else it hits the outer wall)."""
    b = np.einsum("ij,ij->i", origins, directions)
    c = np.einsum("ij,ij->i", origins, origins) - 1.0
    disc = b * b - c
    t = -b - np.sqrt(np.clip(disc, 0.0, None))
    entry = origins + t[:, None] * directions
    return np.asarray((disc > 0) & (t > 0) & (entry @ port >= math.cos(half_angle)), dtype=bool)
