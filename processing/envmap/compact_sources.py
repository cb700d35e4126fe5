"""A sun, resampled: the texels that hold a small bright source, gathered again until converged.

The gather of ``resample`` samples each target pixel ``S x S`` times (``S`` from the source and target
pixel sizes, 5 for a 512-row map into a 256 px fisheye). A sun smaller than a texel is then seen by a handful
of jittered sub-samples, and the texels around it come out 3-8 % apart from a converged gather (relative
L2 over the texels; measured for ``builtin:sun-sky``, where they carry most of the energy). Energy
balancing keeps the sun's total but not how it is shared between the texels it touches, and for a mirror
ball, whose pixels each see one or two texels, that sharing is the image.

``refine_compact_sources`` finds the texels that hold a compact bright source: a texel carries at least
``SHARE`` of the whole map's energy, and is ``CONTRAST`` times brighter than its darkest neighbour. It
gathers those texels and their neighbours again with ``REFINE`` x ``REFINE`` sub-samples, and replaces
them (64 x 64, at most ``MAX_SAMPLES`` sub-samples in all). On the benchmark's 256 px fisheye under the sun
and sky the lighting is then 0.3-0.4 % from a converged gather, against 2.7-5.3 % for the default
gather alone, for 0-0.3 s more. 32 x 32 was not enough on 3-degree texels: a mirror under a 2-degree sun
came out 1.8 % from a 48 x 48 gather (tests/app/test_gl_preview.py). A softbox's edge is not refined:
each of its texels carries a small share of a studio's energy, and an edge's error averages out along it.
The refined texels are not energy-balanced: the total moves by up to 0.2 %.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from .domains import Domain

FloatArray = NDArray[np.float64]

#: Share of the whole map's energy a texel must carry to be refined.
SHARE = 1e-3
#: How much brighter than its darkest neighbour (3 x 3) the texel must be.
CONTRAST = 4.0
#: Sub-samples per side of a refined texel, and the most sub-samples of all refined texels together.
REFINE, MAX_SAMPLES = 64, 3_000_000


#: The resampling onto a domain with so many sub-samples a side, ``(H, W, 3)``.
GatherFunction = Callable[[Domain, int], FloatArray]


def compact_source_texels(radiance: FloatArray, solid_angles: FloatArray) -> NDArray[np.bool_]:
    """The ``(H, W)`` mask of texels to refine (with their 8 neighbours), from a first gather's
    ``radiance`` ``(H, W, 3)`` on a domain of pixel ``solid_angles`` ``(H, W)``."""
    valid = solid_angles > 0
    level = np.where(valid, radiance.max(axis=-1), 0.0)
    energy = level * solid_angles
    total = float(energy.sum())
    if not total > 0:
        return np.zeros(level.shape, dtype=bool)
    padded = np.pad(np.where(valid, level, np.inf), 1, constant_values=np.inf)
    h, w = level.shape
    darkest = np.min(
        [padded[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w] for dr in (-1, 0, 1) for dc in (-1, 0, 1)],
        axis=0,
    )
    seeds = valid & (energy >= SHARE * total) & (level > CONTRAST * darkest)
    grown = np.pad(seeds, 1)
    mask = np.zeros_like(seeds)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            mask |= grown[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]
    out: NDArray[np.bool_] = mask & valid
    return out


def refine_compact_sources(
    radiance: FloatArray,
    domain: Domain,
    gather: GatherFunction,
) -> FloatArray:
    """``radiance`` ``(H, W, 3)`` with the texels of ``compact_source_texels`` gathered again by
    ``gather(domain_of_those_texels, REFINE)`` (the same resampling, unbalanced, ``REFINE`` sub-samples
    a side, fewer if there are more than ``MAX_SAMPLES`` in all). A new array; ``radiance`` itself when
    nothing needs refining."""
    mask = compact_source_texels(radiance, domain.solid_angles)
    if not mask.any():
        return radiance
    only = dataclasses.replace(domain, solid_angles=np.where(mask, domain.solid_angles, 0.0))
    fine = gather(only, max(2, min(REFINE, math.isqrt(MAX_SAMPLES // int(mask.sum())))))
    out = radiance.copy()
    out[mask] = fine[mask]
    return out
