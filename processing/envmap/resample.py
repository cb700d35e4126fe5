"""Resampling environment maps: to another layout, under a rotation, or into the fisheye domain.

The gather: every target pixel is the solid-angle-weighted mean of ``S`` x ``S`` stratified sub-samples,
each of which looks the source up in its solid-angle-weighted mip pyramid (:mod:`.filtering`) at the level
where one source pixel is as large as the sub-sample. Uniform maps therefore stay uniform and fine patterns
average out instead of aliasing.

A gather alone does not keep energy exactly: a sun a few source pixels wide is seen by a handful of
sub-samples and its integral comes out a few percent off, depending on where the samples fall (2.5 % measured
for a 0.5-degree sun into a 128 x 128 fisheye). With ``conserve_energy`` (the default) the gather, a sparse
matrix ``K`` from source pixels to target pixels, is balanced: scalings ``a`` per target and ``b`` per source
pixel are found (Sinkhorn's alternating normalisation) so that ``diag(a) K diag(b)`` still averages (a uniform
map stays uniform) and also passes every source pixel's energy ``L_i Omega_i`` on whole (to 0.5 %), so
the target's energy ``sum_j L'_j Omega_j`` equals the source's ``sum_i L_i Omega_i`` for every image and
rotation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import sparse

from .. import rotation as rotation_checks
from ..errors import InputError
from ..fisheye import FisheyeCalibration
from . import filtering, layouts
from .compact_sources import refine_compact_sources
from .domains import Domain, fisheye_domain, layout_domain

FloatArray = NDArray[np.float64]

#: Sub-samples per target pixel are chosen this much finer (linearly) than the source's pixels.
OVERSAMPLE = 1.0
#: Upper bound on the total number of sub-samples; beyond it the mip levels do the filtering.
MAX_SAMPLES = 3_000_000
#: Sub-samples per batch: bounds the memory of one batch to some tens of MB.
BATCH_SAMPLES = 1 << 17
#: Balancing stops once every source pixel passes on its energy to within this fraction.
BALANCE_TOLERANCE = 5e-3
MAX_BALANCE_ITERATIONS = 400
#: A source pixel whose share is off by more than :data:`BALANCE_STALL_OFF` and moves by less than
#: :data:`BALANCE_STALL_RESPONSE` of each column step, :data:`BALANCE_STALL_ITERATIONS` steps in a row, cannot
#: be balanced (``GatherOperator.balance``). Pixels that are merely slow sit within a percent of 1 and move
#: by several percent of the step (measured: 512-row maps into 64-384 px fisheyes).
BALANCE_STALL_OFF = 4 * BALANCE_TOLERANCE
BALANCE_STALL_RESPONSE = 1e-2
BALANCE_STALL_ITERATIONS = 5
_SEED = 20030625  # fixed: a resampling is deterministic


def check_image(image: ArrayLike, *, name: str = "environment map") -> FloatArray:
    """``image`` as float64 ``(H, W, 3)``; :class:`InputError` on a wrong shape or non-finite values."""
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[2] != 3:
        raise InputError(f"{name}: expected an RGB image of shape (H, W, 3), got shape {a.shape}")
    if not np.issubdtype(a.dtype, np.floating) and not np.issubdtype(a.dtype, np.integer):
        raise InputError(f"{name}: expected numbers, got dtype {a.dtype}")
    out = np.asarray(a, dtype=np.float64)
    bad = int(np.count_nonzero(~np.all(np.isfinite(out), axis=-1)))
    if bad:
        raise InputError(f"{name}: {bad} pixel(s) are NaN or infinite")
    return out


def check_rotation(rotation: ArrayLike | None) -> FloatArray:
    """A 3 x 3 rotation matrix (identity for None); raises :class:`InputError` if it is not one."""
    return np.eye(3) if rotation is None else rotation_checks.check_rotation(rotation)


def choose_supersample(domain: Domain, source_solid_angles: FloatArray) -> int:
    """Sub-samples per side ``S`` so sub-samples of the largest target pixel are finer than source pixels.

    Capped so that ``S^2`` times the number of target pixels stays within :data:`MAX_SAMPLES`.
    """
    target = domain.solid_angles[domain.solid_angles > 0]
    source = source_solid_angles[source_solid_angles > 0]
    ratio = float(target.max()) / float(source.mean())
    s = max(2, math.ceil(OVERSAMPLE * math.sqrt(ratio)))
    cap = max(1, math.isqrt(MAX_SAMPLES // max(1, target.size)))
    return int(min(s, cap, 32))


def resample_to_domain(
    image: ArrayLike,
    layout: str,
    domain: Domain,
    *,
    rotation: ArrayLike | None = None,
    supersample: int | None = None,
    conserve_energy: bool = True,
) -> FloatArray:
    """Radiance of environment ``image`` (``layout``), rotated by ``rotation``, on every pixel of ``domain``.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3)
        Linear radiance; pixels off the layout's map are ignored.
    layout : str
        Layout of ``image`` (see :mod:`.layouts`).
    domain : Domain
        The target grid.
    rotation : ndarray, shape (3, 3), optional
        ``R`` with ``L'(d) = L(R^-1 d)``: a light at ``d`` ends up at ``R d``.
    supersample : int, optional
        Sub-samples per side of each target pixel; by default :func:`choose_supersample`.
    conserve_energy : bool
        Balance the gather (see the module) so that ``sum(out * domain.solid_angles)`` equals the source's
        energy ``sum(L * Omega)`` (to :data:`BALANCE_TOLERANCE`) while uniform maps stay uniform.

    Returns
    -------
    ndarray, shape ``domain.shape + (3,)``, float64
        Radiance per target pixel, 0 where ``domain.solid_angles`` is 0.
    """
    src = check_image(image)
    layouts.check_layout(layout)
    shape = (int(src.shape[0]), int(src.shape[1]))
    layouts.layout_size(layout, shape)
    R = check_rotation(rotation)
    omega = layouts.solid_angle_map(layout, shape)
    s = choose_supersample(domain, omega) if supersample is None else int(supersample)
    if s < 1:
        raise InputError(f"supersample must be at least 1, got {supersample}")
    op = gather_operator(layout, shape, domain, rotation=R, supersample=s)
    a, b = op.balance() if conserve_energy else (np.ones(op.texels.size), np.ones(shape))
    values = a[:, None] * op.apply(src * b[..., None])
    out = np.zeros((domain.shape[0] * domain.shape[1], 3))
    out[op.texels] = values
    return out.reshape((*domain.shape, 3))


@dataclass(frozen=True)
class GatherOperator:
    """The resampling as a sparse linear map from source pixels to target pixels.

    ``target[texels] = matrix @ reduce(pyramid, L * Omega)``: each row is one target pixel's mean over its
    sub-samples' trilinear look-ups, in the source's mip pyramid (:mod:`.filtering`).

    Attributes
    ----------
    matrix : scipy.sparse.csr_matrix, shape (len(texels), pyramid.size)
        Per steradian of pyramid node: applied to ``reduce(pyramid, Omega)`` every row sums to 1.
    texels : ndarray of int
        Flat indices of the target pixels with non-zero solid angle (the rows).
    pyramid : PyramidLayout
        The source's mip pyramid.
    source_solid_angles : ndarray, shape (H, W)
        Steradians per source pixel.
    target_solid_angles : ndarray, shape (len(texels),)
        Steradians per target pixel (the rows).
    """

    matrix: Any
    texels: NDArray[np.int64]
    pyramid: filtering.PyramidLayout
    source_solid_angles: FloatArray
    target_solid_angles: FloatArray

    def apply(self, image: FloatArray) -> FloatArray:
        """Target radiance ``(len(texels), 3)`` of a source ``image`` ``(H, W, 3)``, before balancing."""
        energy = filtering.reduce(self.pyramid, image * self.source_solid_angles[..., None])
        return np.asarray(self.matrix @ energy)

    def balance(self) -> tuple[FloatArray, FloatArray]:
        """Scalings ``a`` (per target pixel) and ``b`` (per source pixel) making the gather conserve energy.

        ``T = a * gather(b * L)`` has rows that average (uniform in, uniform out) and columns that pass every
        source pixel's energy ``L_i Omega_i`` on whole: Sinkhorn's alternate row and column scaling, run until
        the worst source pixel's share is within :data:`BALANCE_TOLERANCE` of 1. Source pixels that no look-up
        reaches keep ``b = 1`` (their light is lost; :func:`choose_supersample` and the mip levels make that
        rare), and so do the few that cannot be balanced (below).
        """
        omega = self.source_solid_angles
        on_map = omega > 0
        # The two marginals must carry the same total; the target's solid angles sum to 4 pi only to
        # their own quadrature error (parts in 1e7 for the fisheye), so scale them to the source's.
        target = self.target_solid_angles * (omega.sum() / self.target_solid_angles.sum())
        matrix_t = self.matrix.T.tocsr()
        reached = filtering.expand(self.pyramid, np.asarray(matrix_t @ np.ones(self.texels.size))) > 0
        # Only the active source pixels are scaled: the loop works on them alone (a flat index list), and
        # scatters them into one reused full-size image for the pyramid's block sums; a pixel given up on
        # (below) stays in that image at b = 1.
        active = np.flatnonzero((on_map & reached).reshape(-1))
        omega_active = omega.reshape(-1)[active]
        b_active = np.ones(active.size)
        scaled = np.ones(active.size, dtype=bool)
        stalled = np.zeros(active.size, dtype=np.int64)
        previous = np.ones(active.size)  # share before the last column step
        step = np.zeros(active.size)  # log of the factor that step divided b by
        weighted = np.zeros(omega.size)
        a = np.ones(self.texels.size)
        for _ in range(MAX_BALANCE_ITERATIONS):
            weighted[active] = omega_active * b_active
            rows = np.asarray(self.matrix @ filtering.reduce(self.pyramid, weighted.reshape(omega.shape)))
            a = np.where(rows > 0, 1.0 / np.where(rows > 0, rows, 1.0), 0.0)
            passed = filtering.expand(self.pyramid, np.asarray(matrix_t @ (a * target))).reshape(-1)
            share = b_active * passed[active]
            off = scaled & (np.abs(share - 1.0) >= BALANCE_TOLERANCE)
            if not off.any():
                break
            # A pixel whose share stays put while its b grows owns the target pixels that reach it: they
            # carry less than its energy (a sliver of solid angle at a lat-long pole or the fisheye's rim,
            # 1 of 524 288 pixels for a 512-row map into a 128 px fisheye). Scaling it on would only let it
            # drown those target pixels (b grew to 1e33 in 400 steps) while every other pixel waits; so it
            # is given up on, back at b = 1, and the rest balance around it.
            response = np.abs(np.log(share / previous))
            far = np.abs(share - 1.0) > BALANCE_STALL_OFF
            still = off & far & (response < BALANCE_STALL_RESPONSE * step)
            stalled = np.where(still, stalled + 1, 0)
            stuck = stalled >= BALANCE_STALL_ITERATIONS
            if stuck.any():
                scaled &= ~stuck
                b_active[stuck] = 1.0
                stalled[stuck] = 0
            # Over-relaxed column step, share ** 1.5 (measured to cut the iterations by about a third),
            # written as share * sqrt(share): a general power costs several times as much.
            factor = np.where(scaled, share * np.sqrt(share), 1.0)
            b_active /= factor
            previous, step = share, np.abs(np.log(factor))
        b = np.ones(omega.size)
        b[active] = b_active
        return a, b.reshape(omega.shape)


def gather_operator(
    layout: str, shape: tuple[int, int], domain: Domain, *, rotation: FloatArray, supersample: int
) -> GatherOperator:
    """The sparse gather from a ``layout`` map of ``shape`` onto ``domain`` (see :class:`GatherOperator`)."""
    omega = layouts.solid_angle_map(layout, shape)
    pyramid = filtering.PyramidLayout.for_shape(shape)
    omega_nodes = filtering.reduce(pyramid, omega)
    texels = np.nonzero(domain.solid_angles.reshape(-1) > 0)[0]
    # Source pixel solid angles vanish at the lat-long poles and a disk's rim; floor them so the mip
    # level stays finite there.
    omega_floor = float(omega[omega > 0].min())
    s = supersample
    per = max(1, BATCH_SAMPLES // (s * s))
    width = domain.shape[1]
    sub = np.arange(s * s)
    blocks = []
    for number, start in enumerate(range(0, texels.size, per)):
        row_index = np.repeat(np.arange(start, min(start + per, texels.size)), s * s)
        texel = texels[row_index]
        # Stratified jitter: one random point in each of the S x S cells of a pixel, seeded per batch.
        jitter = np.random.default_rng([_SEED, number]).random((2, texel.size))
        k = np.tile(sub, texel.size // (s * s))
        rows = texel // width + (k // s + jitter[0]) / s
        cols = texel % width + (k % s + jitter[1]) / s
        d = domain.directions(rows, cols)
        sample_omega = domain.density(rows, cols) / (s * s)
        ok = np.all(np.isfinite(d), axis=-1) & (sample_omega > 0)
        row_index, sample_omega, d = row_index[ok], sample_omega[ok], d[ok]
        src_rows, src_cols = layouts.direction_to_pixel(layout, shape, d @ rotation)  # rows of R^-1 d = R^T d
        pixel_omega = layouts.solid_angle_density(layout, shape, src_rows, src_cols)
        level = 0.5 * np.log2(sample_omega / np.maximum(pixel_omega, omega_floor))
        sample, node, weight, usable = filtering.trilinear_weights(
            pyramid, omega_nodes, src_rows, src_cols, level, wrap_columns=layout == layouts.LATLONG
        )
        # Each target pixel is the solid-angle-weighted mean of its usable sub-samples.
        w_sample = np.where(usable, sample_omega, 0.0)
        total = np.bincount(row_index, weights=w_sample, minlength=texels.size)
        norm = w_sample / np.where(total[row_index] > 0, total[row_index], 1.0)
        blocks.append(
            sparse.csr_matrix(
                (weight * norm[sample], (row_index[sample], node)), shape=(texels.size, pyramid.size)
            )
        )
    matrix = blocks[0]
    for block in blocks[1:]:
        matrix = matrix + block
    return GatherOperator(
        matrix=matrix,
        texels=texels,
        pyramid=pyramid,
        source_solid_angles=omega,
        target_solid_angles=domain.solid_angles.reshape(-1)[texels],
    )


def matching_size(src_layout: str, src_shape: tuple[int, ...], dst_layout: str) -> int:
    """``size`` of ``dst_layout`` with about as many map pixels as ``src_layout`` at ``src_shape``."""
    n = layouts.layout_size(src_layout, src_shape)
    count = {
        "latlong": 2.0,
        "angular": math.pi / 4,
        "mirrorball": math.pi / 4,
        "cube": 6.0,
        "cube-vertical": 6.0,
    }
    return max(1, round(n * math.sqrt(count[src_layout] / count[dst_layout])))


def resample(
    image: ArrayLike,
    src_layout: str,
    dst_layout: str,
    *,
    size: int | None = None,
    rotation: ArrayLike | None = None,
    supersample: int | None = None,
    conserve_energy: bool = True,
) -> FloatArray:
    """Convert ``image`` from ``src_layout`` to ``dst_layout``, optionally rotating the environment.

    ``size`` is the target's resolution as in :func:`.layouts.layout_shape` (default: about as many map
    pixels as the source). Returns float64 radiance of shape ``layout_shape(dst_layout, size) + (3,)``,
    0 off the target's map.
    """
    src = check_image(image)
    layouts.check_layout(src_layout)
    layouts.check_layout(dst_layout)
    n = matching_size(src_layout, src.shape, dst_layout) if size is None else size
    domain = layout_domain(dst_layout, layouts.layout_shape(dst_layout, n))
    return resample_to_domain(
        src, src_layout, domain, rotation=rotation, supersample=supersample, conserve_energy=conserve_energy
    )


def rotate_envmap(
    image: ArrayLike, layout: str, rotation: ArrayLike, *, supersample: int | None = None
) -> FloatArray:
    """The environment rotated by ``rotation`` (``L'(d) = L(R^-1 d)``), in the same layout and size."""
    src = check_image(image)
    return resample(
        src,
        layout,
        layout,
        size=layouts.layout_size(layout, src.shape),
        rotation=rotation,
        supersample=supersample,
    )


def envmap_to_fisheye(
    image: ArrayLike,
    layout: str,
    calib: FisheyeCalibration,
    *,
    rotation: ArrayLike | None = None,
    supersample: int | None = None,
    conserve_energy: bool = True,
) -> FloatArray:
    """The environment's radiance per fisheye texel, shape ``(calib.height, calib.width, 3)``, float64.

    Texel ``p`` holds the mean radiance over the lighting directions it sees, so that
    ``sum(out * fisheye.solid_angle_map(calib)[..., None])`` is the environment's total energy and a
    relit pixel is ``sum_p R(p) out[p] dOmega_p``. Texels outside the image circle are 0. With the
    automatic ``supersample``, the texels that hold a small bright source (a sun) are gathered again until
    converged (``compact_sources``).
    """
    domain = fisheye_domain(calib)
    out = resample_to_domain(
        image, layout, domain, rotation=rotation, supersample=supersample, conserve_energy=conserve_energy
    )
    if supersample is not None:
        return out

    def gather(only: Domain, refine: int) -> FloatArray:
        return resample_to_domain(
            image, layout, only, rotation=rotation, supersample=refine, conserve_energy=False
        )

    return refine_compact_sources(out, domain, gather)
