"""``FieldKernel.pixel`` for a linear camera, fused: the same chain on the sphere's pixels alone.

The reference (``FieldKernel.pixel``) merges every pixel of the frame in float64 numpy with a dozen
frame-sized temporaries a pass, then divides, averages, subtracts and selects on whole frames. Here:

1. ``hdr_fast.merge_linear_elements`` merges only the samples of pixels that see the sphere (positive
   solid angle: what ``L_avg`` integrates and the field stores), dark correction fused in, bit for bit the
   reference's radiance and clip flags;
2. the flat field, ``L_avg`` and ``R = (L - rho L_avg) / k`` run on those pixels in two compiled passes,
   ``L_avg`` being the known pixels' solid-angle sum plus, for each region the object hides, its solid
   angle times the median of its ring (``bounce_light.average_radiance``'s rule, its rings found once per
   kernel by the reference's own ``bounce_light.fill_regions``), so it differs from the reference's by
   float64 summation order alone; the second pass writes each stored texel's float32 reflectance and clip
   flag.

The field matches the reference's to float32 rounding (tested: relative L2 below 1e-6). An 8-bit camera
(merged through its response) takes the reference path.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np
from numba import njit
from numpy.typing import NDArray

from dualstage.processing import bounce_light
from dualstage.processing.errors import InputError
from dualstage.processing.hdr_fast import merge_linear_elements

from .stage_clock import StageClock

Chain = tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.float64]]


class KernelMaps(Protocol):
    """What the fused chain takes from a ``FieldKernel``: its masks and maps (H, W), constants, and the
    reference chain (for the error a bad input gets)."""

    solid_angle: NDArray[np.float64]
    flat: NDArray[np.float64]
    port: NDArray[np.bool_]
    hidden: NDArray[np.bool_]
    valid: NDArray[np.bool_]
    measured: NDArray[np.bool_]
    albedo: NDArray[np.float64]
    scale: NDArray[np.float64]
    black_level: float
    saturation: float
    electrons_per_dn: float
    read_noise: float

    def reference_pixel(
        self,
        frames: NDArray[Any],
        exposure_times: NDArray[np.float64],
        dark: NDArray[np.float32] | None,
        clock: StageClock | None = None,
    ) -> Chain: ...


#: ``bounce_light.average_radiance``'s default ring width around a region it fills, px.
RING_WIDTH = 4


class FusedPixel:
    """The fused chain for one ``FieldKernel`` (its masks, maps and constants); see the module docstring."""

    def __init__(self, kernel: KernelMaps) -> None:
        self.kernel = kernel
        omega = np.asarray(kernel.solid_angle, dtype=np.float64)
        height, width = omega.shape
        sphere = omega > 0
        #: (P,) flat pixel index of every pixel that sees the sphere; (P * 3,) their samples.
        self.pixels = np.flatnonzero(sphere)
        self.samples = (self.pixels[:, None] * 3 + np.arange(3)).ravel()
        where = np.full(height * width, -1, np.int64)
        where[self.pixels] = np.arange(self.pixels.size)
        self.flat = np.asarray(kernel.flat, dtype=np.float64).ravel()[self.pixels]
        self.scale = np.broadcast_to(np.asarray(kernel.scale, dtype=np.float64), (3,)).copy()
        port = np.asarray(kernel.port, bool)
        fill = np.asarray(kernel.hidden, bool) & sphere
        known = sphere & ~fill
        target = fill & ~port
        #: (P,) solid angle of each known, non-port pixel (0 elsewhere); regions: (their solid angle, ring).
        self.known_weight = np.where(known & ~port, omega, 0.0).ravel()[self.pixels]
        self.regions: list[tuple[float, NDArray[np.int64]]] = []
        for rows, cols, region, ring in bounce_light.fill_regions(
            target, known & ~port & ~target, RING_WIDTH
        ):
            ring_rows, ring_cols = np.nonzero(ring)
            flat_ring = (ring_rows + rows.start) * width + ring_cols + cols.start
            self.regions.append((float(omega[rows, cols][region].sum()), where[flat_ring]))
        valid = np.asarray(kernel.valid, bool).ravel()
        #: (N,) position among the sphere's pixels of each stored texel (``valid_mask`` order).
        self.texels = where[np.flatnonzero(valid)]
        if np.any(self.texels < 0):
            raise InputError("calibration: a valid fisheye texel has no solid angle")

    def pixel(
        self,
        frames: NDArray[Any],
        exposure_times: NDArray[np.float64],
        dark: NDArray[np.float32] | None,
        clock: StageClock | None = None,
    ) -> Chain:
        """As ``FieldKernel.pixel``: reflectance ``(N, 3)`` float32 1/sr, clipped ``(N,)``, ``L_avg`` (3,);
        each stage's time goes on ``clock`` (``stage_clock``) when given."""
        k = self.kernel
        count = frames.shape[0]
        raw = frames.reshape(count, -1)  # a view when each frame is contiguous (a block's are)
        offsets = None if dark is None else np.asarray(dark, dtype=np.float32).reshape(count, -1)
        merged, clip = merge_linear_elements(
            raw,
            self.samples,
            exposure_times,
            offsets,
            black_level=k.black_level,
            saturation=k.saturation,
            gain=k.electrons_per_dn,
            read_noise=k.read_noise,
        )
        merged = merged.reshape(-1, 3)
        if clock is not None:
            clock.lap("merge")
        l_avg = _known_sum(merged, self.flat, self.known_weight)
        for weight, ring in self.regions:
            l_avg += weight * np.median(merged[ring] / self.flat[ring, None], axis=0)
        l_avg /= 4.0 * math.pi
        if not np.all(np.isfinite(l_avg)):
            return k.reference_pixel(frames, exposure_times, dark)  # its error names what is wrong
        floor = k.albedo * np.maximum(l_avg, 0.0)
        if clock is not None:
            clock.lap("bounce_light")
        reflectance = np.empty((self.texels.size, 3), np.float32)
        clipped = np.empty(self.texels.size, np.bool_)
        _texels(
            merged,
            clip.reshape(-1, 3),
            self.flat,
            self.texels,
            k.measured,
            floor,
            self.scale,
            reflectance,
            clipped,
        )
        if clock is not None:
            clock.lap("map")
        return reflectance, clipped, l_avg


@njit(nogil=True, cache=True, error_model="numpy")
def _known_sum(merged: Any, flat: Any, weight: Any) -> Any:
    """``sum_p weight[p] * merged[p] / flat[p]`` per channel, float64 (3,)."""
    total = np.zeros(3)
    for p in range(merged.shape[0]):
        if weight[p] != 0.0:
            for c in range(3):
                total[c] += weight[p] * (np.float64(merged[p, c]) / flat[p])
    return total


@njit(nogil=True, cache=True, error_model="numpy")
def _texels(  # noqa: PLR0917 - the pass's arrays, in and out
    merged: Any,
    clip: Any,
    flat: Any,
    texels: Any,
    measured: Any,
    floor: Any,
    scale: Any,
    out: Any,
    clipped: Any,
) -> None:
    """Each stored texel ``n`` (sphere pixel ``texels[n]``): ``((L / flat - floor) / scale)`` as float32, 0
    where it is not ``measured``; ``clipped``: any channel clipped, and measured."""
    for n in range(texels.shape[0]):
        p = texels[n]
        if measured[n]:
            any_clip = False
            for c in range(3):
                out[n, c] = np.float32(((np.float64(merged[p, c]) / flat[p]) - floor[c]) / scale[c])
                any_clip = any_clip or clip[p, c]
            clipped[n] = any_clip
        else:
            for c in range(3):
                out[n, c] = 0.0
            clipped[n] = False
