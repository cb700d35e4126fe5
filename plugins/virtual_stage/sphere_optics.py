"""The integrating sphere: its ports, and the wall radiance a reflectance function produces.

A Lambertian sphere with black ports solves exactly (docs/radiometry.md, "Bounce light"): direct light
``B_d = rho Phi R / (pi R_s^2)`` per channel (``R`` the recorded reflectance function, 1/sr; ``Phi`` the
laser power in the channel, W; ``R_s`` the sphere radius, m), and a uniform indirect floor ``B_i = rho L_avg``
with ``L_avg = A_d / (1 - rho (1 - f))``, ``A_d`` the solid-angle mean of ``B_d`` and ``f`` the fraction
of the sphere that is port. Radiances are in W m^-2 sr^-1.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from dualstage.processing.fisheye import Port

from .config import SphereConfig
from .galvo_model import laser_port_direction
from .reflectance import CAMERA_POLE, PixelGeometry
from .scenes import Scene

FloatArray = NDArray[np.float64]


def sphere_ports(sphere: SphereConfig) -> tuple[Port, ...]:
    """The camera (zenith), laser and stand (nadir) ports; a stand of size 0 is left out."""
    ports = [
        Port("camera", (0.0, 0.0, 1.0), math.radians(sphere.camera_port_half_angle_deg)),
        Port("laser", tuple(laser_port_direction(sphere)), math.radians(sphere.laser_port_half_angle_deg)),
    ]
    if sphere.stand_port_half_angle_deg > 0:
        ports.append(Port("stand", (0.0, 0.0, -1.0), math.radians(sphere.stand_port_half_angle_deg)))
    return tuple(ports)


def port_fraction(ports: tuple[Port, ...]) -> float:
    """Fraction of the sphere's solid angle taken by the (non-overlapping) port caps."""
    return sum((1.0 - math.cos(p.half_angle)) / 2.0 for p in ports)


def wall_gloss_factor(sphere: SphereConfig, pixels: PixelGeometry) -> NDArray[np.float32]:
    """Per pixel, the camera's view of a glossy wall relative to a Lambertian one, shape (N,).

    The wall's BRDF is ``rho / pi ((1 - g) + g (n + 2) / 2 cos^n a)`` with ``a`` the angle between the view
    toward the camera and the mirror direction of light arriving from the sphere centre (exact for light
    from a small object at the centre). ``g = 0`` (the default) gives 1 everywhere.
    """
    g = sphere.wall_gloss
    if g == 0.0:
        return np.ones(pixels.walls.shape[0], dtype=np.float32)
    walls = pixels.walls
    view = CAMERA_POLE - walls
    view /= np.maximum(np.linalg.norm(view, axis=1, keepdims=True), 1e-300)
    # Light from the centre arrives along +P; reflected about the inward normal -P it returns along -P.
    cos_a = np.clip(np.einsum("ij,ij->i", -walls, view), 0.0, 1.0)
    n = sphere.wall_gloss_exponent
    return np.asarray((1.0 - g) + g * (n + 2.0) / 2.0 * cos_a**n, dtype=np.float32)


class IntegratingSphere:
    """Turns reflectance functions into the wall radiance each fisheye pixel sees."""

    def __init__(self, sphere: SphereConfig, pixels: PixelGeometry, scene: Scene) -> None:
        self.config = sphere
        self.pixels = pixels
        self.ports = sphere_ports(sphere)
        self.albedo = np.asarray(sphere.albedo, dtype=np.float64)
        self.port_fraction = port_fraction(self.ports)
        self.gloss = wall_gloss_factor(sphere, pixels)
        ambient = np.array([obj.material.ambient for obj in scene.objects] or np.zeros((0, 3)))
        self._ambient = ambient.reshape(-1, 3)

    def direct_scale(self, channel_power: FloatArray) -> FloatArray:
        """``rho Phi_c / (pi R_s^2)``: W m^-2 sr^-1 of direct wall radiance per unit reflectance, (3,)."""
        return self.albedo * np.asarray(channel_power) / (math.pi * self.config.radius_m**2)

    def average_radiance(self, reflectance: NDArray[np.float32], channel_power: FloatArray) -> FloatArray:
        """The exact ``L_avg`` (3,), W m^-2 sr^-1, of the balance for this reflectance function."""
        direct = self.direct_scale(channel_power)
        mean_direct = direct * (self.pixels.solid_angle @ reflectance.astype(np.float64)) / (4.0 * math.pi)
        return np.asarray(mean_direct / (1.0 - self.albedo * (1.0 - self.port_fraction)))

    def radiance(self, reflectance: NDArray[np.float32], channel_power: FloatArray) -> NDArray[np.float32]:
        """What each in-circle pixel sees, shape (N, 3), W m^-2 sr^-1.

        Wall pixels: direct (times the gloss factor) plus the floor; ports: 0; pixels that see the object:
        the object's ambient reflectance times ``L_avg`` (it is lit by the whole sphere; approximated).
        """
        l_avg = self.average_radiance(reflectance, channel_power)
        scale = self.direct_scale(channel_power).astype(np.float32)
        out = reflectance * scale[None, :]
        if self.config.wall_gloss:
            out *= self.gloss[:, None]
        out += (self.albedo * l_avg).astype(np.float32)[None, :]
        self.pixels.darken_ports(out)
        seen = self.pixels.seen_object
        hidden = seen >= 0
        if hidden.any():
            out[hidden] = (self._ambient[seen[hidden]] * l_avg[None, :]).astype(np.float32)
        return out
