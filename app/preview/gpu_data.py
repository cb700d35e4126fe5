"""What the preview renderer uploads, as numpy arrays: the transport's terms and the environment texture."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from dualstage.instrument.environment import EnvironmentMap
from dualstage.processing import envmap
from dualstage.processing.envmap import layouts
from dualstage.processing.errors import InputError
from dualstage.processing.fisheye import FisheyeCalibration, normalized_to_camera_ray, solid_angle_density
from dualstage.processing.preview_transport import PreviewTransport


def pack_terms(transport: PreviewTransport) -> tuple[NDArray[np.uint32], NDArray[np.uint32]]:
    """``(offsets, terms)`` for the gather's storage buffers (``gather.frag``): offsets ``(P + 1,)`` and
    terms ``(T, 4)`` uint32, ``(index, r, g, b)`` with the values as float32 bits (float16 values convert
    exactly)."""
    count = transport.terms
    if count >= 2**32:
        raise InputError(f"preview transport: {count} terms do not fit the GPU's 32-bit offsets")
    terms = np.empty((count, 4), dtype=np.uint32)
    terms[:, 0] = transport.index
    terms[:, 1:] = np.asarray(transport.values, dtype=np.float32).view(np.uint32)
    return transport.offsets.astype(np.uint32), terms


def unrotated_latlong(env: EnvironmentMap) -> NDArray[np.float64]:
    """``env``'s image as a lat-long map *without* its rotation (the renderer rotates in the shader):
    the image itself for a lat-long map, else resampled once to about as many pixels."""
    if env.layout == layouts.LATLONG:
        return env.image
    size = envmap.matching_size(env.layout, env.image.shape, layouts.LATLONG)
    return envmap.resample(env.image, env.layout, layouts.LATLONG, size=size)


def weighted_latlong(image: NDArray[np.floating]) -> NDArray[np.float32]:
    """``(H, W, 4)`` float32: ``(L w, w)`` with ``w`` each row's solid angle over the largest row's.

    Box-filtered mipmaps of this hold each block's mean energy and mean solid angle, so ``rgb / a`` of
    any (tri)linear look-up is the solid-angle-weighted mean radiance around the point, as
    ``processing.envmap.filtering``'s pyramid gives on the CPU.
    """
    h = int(image.shape[0])
    edges = np.cos(np.arange(h + 1) * (math.pi / h))
    weight = edges[:-1] - edges[1:]
    weight = weight / weight.max()
    out = np.empty((*image.shape[:2], 4), dtype=np.float32)
    out[..., :3] = image * weight[:, None, None]
    out[..., 3] = weight[:, None]
    return out


def min_texel_solid_angle(shape: tuple[int, int]) -> float:
    """Steradians of the smallest texel of a lat-long map of ``(H, W)`` (a polar row's)."""
    h, w = shape
    return 2.0 * math.pi / w * (1.0 - math.cos(math.pi / h))


def lens_profile(calib: FisheyeCalibration, samples: int = 4096) -> NDArray[np.float32]:
    """``(samples + 1, 2)`` float32 at radii ``r = k / samples`` of the image circle: ``cos phi`` of the
    camera ray there and the steradians per unit normalised image area (``processing.fisheye``'s lens
    model with its radial correction, so the shader needs no inverse of it)."""
    r = np.linspace(0.0, 1.0, samples + 1)
    cos_phi = -normalized_to_camera_ray(calib, r, np.zeros_like(r))[:, 2]
    density = solid_angle_density(calib, r, np.zeros_like(r))
    return np.column_stack([cos_phi, density]).astype(np.float32)
