"""What the preview renderer uploads, as numpy arrays: the transport's terms and the environment texture."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from dualstage.instrument.environment import EnvironmentMap
from dualstage.processing import envmap
from dualstage.processing.envmap import layouts
from dualstage.processing.errors import InputError
from dualstage.processing.fisheye import FisheyeCalibration, normalized_to_camera_ray, solid_angle_density
from dualstage.processing.preview_transport import PreviewTransport

#: Most terms one fragment of the gather sums (``gather.frag``): short enough that a row of thousands is
#: spread over many fragments, long enough that the reduction (``reduce.frag``) is small.
CHUNK_TERMS = 64


def _spread_bits(v: NDArray[np.int64]) -> NDArray[np.int64]:
    """The low 16 bits of ``v`` moved to the even bit positions (``haar_level.frag``'s ``spread``)."""
    v = (v | (v << 8)) & 0x00FF00FF
    v = (v | (v << 4)) & 0x0F0F0F0F
    v = (v | (v << 2)) & 0x33333333
    return (v | (v << 1)) & 0x55555555


def coefficient_slots(size: int) -> NDArray[np.int64]:
    """Where the GPU keeps each Haar coefficient: ``(S * S,)``, the buffer slot of the coefficient at
    ``processing.haar``'s Mallat flat index ``row * S + col``.

    The scaling coefficient is slot 0. The level whose details sit in the ``h x h`` blocks of the Mallat
    layout (``h = 1, 2, ... S / 2``) fills slots ``[h^2, 4 h^2)``: its positions ``(i, j)`` in Morton
    (Z) order, and the three details of one position side by side, horizontal, vertical, diagonal:
    slot ``h^2 + 3 morton(i, j) + t``. A transport row's terms gather round a lobe in the fisheye image,
    so in this order they share cache lines: the gather was 3-5 % faster than in the Mallat layout, where
    each level's neighbouring positions are a row of ``S`` coefficients apart (docs/preview.md).
    """
    if size < 1 or size & (size - 1) or size > 16384:  # 16384: a 4 GB coefficient buffer on the GPU
        raise InputError(f"Haar domain: S must be a power of two up to 16384, got {size}")
    rows, cols = np.divmod(np.arange(size * size, dtype=np.int64), size)
    top = np.maximum(rows, cols)
    h = np.ones_like(top)
    nonzero = top > 0
    h[nonzero] = 1 << np.floor(np.log2(top[nonzero])).astype(np.int64)  # the level's block side
    kind = (rows >= h).astype(np.int64) * 2 + (cols >= h) - 1  # 0 horizontal, 1 vertical, 2 diagonal
    i, j = rows % h, cols % h
    slots: NDArray[np.int64] = h * h + 3 * ((_spread_bits(i) << 1) | _spread_bits(j)) + kind
    slots[0] = 0
    return slots


class PackedTerms(NamedTuple):
    """The gather's storage buffers, uint32: ``terms`` (T, 4) ``(slot, r, g, b)``, the lighting
    coefficient's ``coefficient_slots`` slot and the values as float32 bits; ``chunks`` (K, 2)
    ``[start, end)`` term ranges, each within one row and at most ``CHUNK_TERMS`` long;
    ``chunk_offsets`` (M + 1,): row ``m``'s chunks are ``chunk_offsets[m]:chunk_offsets[m + 1]``."""

    terms: NDArray[np.uint32]
    chunks: NDArray[np.uint32]
    chunk_offsets: NDArray[np.uint32]


def pack_terms(transport: PreviewTransport, chunk: int = CHUNK_TERMS) -> PackedTerms:
    """The transport as ``PackedTerms`` (float16 values convert exactly). Within each row the terms go up
    by coefficient slot (the cache stores them largest first): the gather then walks the lighting's
    coefficients in order, measured 17 % faster on llvmpipe for rows across pixels."""
    count = transport.terms
    if count >= 2**32:
        raise InputError(f"preview transport: {count} terms do not fit the GPU's 32-bit offsets")
    offsets = transport.offsets.astype(np.int64)
    row = np.repeat(np.arange(offsets.size - 1), np.diff(offsets))
    slots = coefficient_slots(transport.size)[transport.index]
    order = np.lexsort((slots, row))
    terms = np.empty((count, 4), dtype=np.uint32)
    terms[:, 0] = slots[order]
    terms[:, 1:] = np.asarray(transport.values, dtype=np.float32)[order].view(np.uint32)
    per_row = -(-np.diff(offsets) // chunk)  # ceil: chunks of each row
    chunk_offsets = np.concatenate([[0], np.cumsum(per_row)])
    row = np.repeat(np.arange(per_row.size), per_row)
    start = offsets[row] + (np.arange(row.size) - chunk_offsets[row]) * chunk
    end = np.minimum(start + chunk, offsets[row + 1])
    chunks = np.column_stack([start, end]).astype(np.uint32)
    return PackedTerms(terms, chunks, chunk_offsets.astype(np.uint32))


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
