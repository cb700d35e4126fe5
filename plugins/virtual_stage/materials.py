"""Surface materials of the virtual scenes and their reflectance, vectorised over many directions.

Scattering materials (``Lambert``, ``Glossy``) are evaluated toward every wall point at once: ``lobes``
gives ``f_r(w_i, w_o) cos(theta_o)`` per sr, what a reflectance function is made of (DESIGN "Units").
Specular materials (``Mirror``, ``Glass``) are followed ray by ray by ``tracer``.
All colours are per camera channel (R, G, B); directions are unit vectors pointing away from the surface.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
Rgb = tuple[float, float, float]


Components = tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]


@dataclass(frozen=True)
class Lobes:
    """``f_r cos(theta_o) = diffuse_rgb * diffuse + specular_rgb * specular`` per sr, over N directions."""

    diffuse_rgb: FloatArray  # (3,)
    diffuse: NDArray[np.float32]  # (N,)
    specular_rgb: FloatArray  # (3,)
    specular: NDArray[np.float32] | None  # (N,) or None

    def rgb(self) -> NDArray[np.float32]:
        """The sum as an array of shape (N, 3)."""
        out = self.diffuse[:, None] * self.diffuse_rgb.astype(np.float32)[None, :]
        if self.specular is not None:
            out += self.specular[:, None] * self.specular_rgb.astype(np.float32)[None, :]
        return out


def _cos_out(normal: FloatArray, w_out: Components) -> NDArray[np.float32]:
    n = normal.astype(np.float32)
    cos_o = w_out[0] * n[0]
    cos_o += w_out[1] * n[1]
    cos_o += w_out[2] * n[2]
    out: NDArray[np.float32] = np.maximum(cos_o, np.float32(0.0), out=cos_o)
    return out


@dataclass(frozen=True)
class Lambert:
    """An ideal diffuse surface: ``f_r = albedo / pi``."""

    albedo: Rgb
    kind: str = "lambert"

    @property
    def ambient(self) -> FloatArray:
        """Fraction of uniform surrounding radiance the surface reflects (what the camera sees of it)."""
        return np.asarray(self.albedo, dtype=np.float64)

    def lobes(self, normal: FloatArray, w_in: FloatArray, w_out: Components) -> Lobes:
        """``f_r cos(theta_o)`` toward the unit directions ``w_out`` (x, y, z components, each (N,));
        ``w_in`` (3,) points back toward the light. Zero below the surface."""
        del w_in
        cos_o = _cos_out(normal, w_out)
        cos_o *= np.float32(1.0 / math.pi)
        return Lobes(np.asarray(self.albedo, dtype=np.float64), cos_o, np.zeros(3), None)

    def describe(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Glossy:
    """Plastic-like: a Lambertian base under a GGX microfacet coat (Walter et al. 2007).

    ``f_r = (1 - F0) diffuse / pi + F(w_o . h) D(h) G(w_i, w_o) / (4 cos_i cos_o)`` with the GGX distribution
    ``D`` of roughness ``alpha``, Smith's separable ``G`` and Schlick's Fresnel from ``f0`` (0.04 for an index
    of 1.5). The base is scaled by ``1 - F0`` so that the sum stays below one. Being single-scattering, the
    coat loses some energy at every angle (with F = 1 and roughness 0.2 its albedo is 0.95 at normal
    incidence, 0.89 at 60 degrees): a known property of this classic model. The coat is colourless.
    """

    diffuse: Rgb
    f0: float
    roughness: float
    kind: str = "glossy"

    @property
    def ambient(self) -> FloatArray:
        return np.asarray(self.diffuse, dtype=np.float64) * (1.0 - self.f0) + self.f0

    def lobes(self, normal: FloatArray, w_in: FloatArray, w_out: Components) -> Lobes:
        f32 = np.float32
        base_rgb = (1.0 - self.f0) * np.asarray(self.diffuse, dtype=np.float64)
        cos_i = float(w_in @ normal)
        cos_o = _cos_out(normal, w_out)
        if cos_i <= 0.0:
            return Lobes(base_rgb, np.zeros_like(cos_o), np.ones(3), None)
        alpha2 = f32(self.roughness**2)
        wi = w_in.astype(np.float32)
        n = normal.astype(np.float32)
        hx, hy, hz = w_out[0] + wi[0], w_out[1] + wi[1], w_out[2] + wi[2]
        inv = 1.0 / np.sqrt(hx * hx + hy * hy + hz * hz)
        cos_h = (hx * n[0] + hy * n[1] + hz * n[2]) * inv
        cos_d = np.clip((hx * wi[0] + hy * wi[1] + hz * wi[2]) * inv, 0.0, 1.0)
        t = cos_h * cos_h * (alpha2 - 1.0) + 1.0
        d = alpha2 / (f32(math.pi) * t * t)
        g_i = 2.0 * cos_i / (cos_i + math.sqrt(alpha2 + (1.0 - alpha2) * cos_i * cos_i))
        g_o = 2.0 * cos_o / (cos_o + np.sqrt(alpha2 + (1.0 - alpha2) * cos_o * cos_o))
        fresnel = f32(self.f0) + f32(1.0 - self.f0) * (1.0 - cos_d) ** 5
        # The 1/cos_o of the microfacet BRDF cancels the reflectance function's cos_o.
        specular = fresnel * d * g_o * f32(g_i / (4.0 * cos_i))
        specular[cos_o <= 0.0] = 0.0
        cos_o *= f32(1.0 / math.pi)
        return Lobes(base_rgb, cos_o, np.ones(3), specular.astype(np.float32))

    def describe(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Mirror:
    """A perfect specular reflector with a per-channel reflectance (polished metal)."""

    reflectance: Rgb
    kind: str = "mirror"

    @property
    def ambient(self) -> FloatArray:
        return np.asarray(self.reflectance, dtype=np.float64)

    def describe(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Glass:
    """A clear dielectric of refractive index ``ior``: exact unpolarised Fresnel at every interface."""

    ior: float
    kind: str = "glass"

    @property
    def ambient(self) -> FloatArray:
        return np.ones(3)  # it shows the surrounding wall, reflected and refracted

    def describe(self) -> dict[str, Any]:
        return asdict(self)


Material = Lambert | Glossy | Mirror | Glass


def fresnel_dielectric(cos_i: FloatArray, eta: FloatArray) -> FloatArray:
    """Unpolarised Fresnel reflectance for light arriving at ``cos_i`` (>= 0) and relative index ``eta`` =
    n_transmitted / n_incident; 1 under total internal reflection. Shapes broadcast."""
    sin_t2 = (1.0 - cos_i**2) / eta**2
    tir = sin_t2 >= 1.0
    cos_t = np.sqrt(np.clip(1.0 - sin_t2, 0.0, None))
    r_s = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    r_p = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    return np.where(tir, 1.0, 0.5 * (r_s**2 + r_p**2))
