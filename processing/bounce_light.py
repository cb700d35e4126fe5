"""Bounce light of the diffuse sphere: its average radiance, its albedo, and subtracting the indirect floor.

Inside an ideal Lambertian sphere every wall point sees every other at ``cos_i = cos_o = d / 2`` (``d`` the
chord, unit radius), so the exchange kernel ``cos_i cos_o / (pi d^2) dA`` is ``dA / (4 pi)`` whatever the
pair: the indirect radiance is the same everywhere, ``rho L_avg``, with ``L_avg`` the solid-angle mean of the
radiance over the whole sphere (the paper's section 6). A fisheye frame sees all of it, so

    L_avg = (1 / 4 pi) sum_pixels L dOmega,

where port pixels are holes (radiance 0) and pixels whose wall the camera cannot see (the object in the middle
of the image) must be estimated, not dropped: dropping them would take their share of the floor out of the
mean. ``average_radiance`` fills each such region with the median of a ring of measured pixels
around it: indirect light is uniform, so the ring's level is the hidden wall's level unless direct light falls
there.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from .errors import InputError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: How far the pixels' solid angles may sum from 4 pi before the frame is taken not to hold the whole sphere.
SPHERE_TOLERANCE = 0.01


def average_radiance(
    frame: ArrayLike,
    solid_angle: ArrayLike,
    *,
    known_mask: ArrayLike | None = None,
    port_mask: ArrayLike | None = None,
    fill_mask: ArrayLike | None = None,
    ring_width: int = 4,
) -> FloatArray:
    """Solid-angle mean radiance over the whole sphere, ``L_avg = (1 / 4 pi) sum L dOmega``.

    Parameters
    ----------
    frame : array_like, shape (H, W) or (H, W, C)
        Linear, black-subtracted radiance of one fisheye frame; not modified.
    solid_angle : array_like, shape (H, W)
        Steradians of sphere each pixel sees (``fisheye.solid_angle_map``); must sum to ``4 pi``.
    known_mask : array_like of bool, shape (H, W), optional
        Pixels whose value is a measurement of the wall; default every pixel with positive solid angle.
    port_mask : array_like of bool, shape (H, W), optional
        Pixels that look into a port: counted as radiance 0, whatever the frame holds there. A port wins
        over the other two masks (the stand port behind the object is still a hole).
    fill_mask : array_like of bool, shape (H, W), optional
        Pixels to estimate although ``known_mask`` holds them, e.g. ``fisheye.object_mask``. Every pixel
        with positive solid angle that is neither known nor a port is estimated too.
    ring_width : int
        Width in pixels of the ring of known, non-port pixels around each connected region to estimate,
        whose solid-angle mean fills the region.

    Returns
    -------
    ndarray of float64, shape () or (C,)
        ``L_avg`` in the frame's radiance units, per channel.

    Raises
    ------
    InputError
        Bad shapes or values, or a region to estimate with no known pixel in its ring.
    """
    values, omega = _check_frame(frame, solid_angle)
    port, known, fill = _masks(omega, known_mask, port_mask, fill_mask)
    filled = _fill_from_rings(values, omega, known, port, fill, ring_width=ring_width)
    weights = np.where(port, 0.0, omega)
    total = np.tensordot(weights, filled, axes=([0, 1], [0, 1]))
    return np.asarray(total / (4.0 * math.pi), dtype=np.float64)


def estimate_albedo(
    frame: ArrayLike,
    solid_angle: ArrayLike,
    *,
    exclude: ArrayLike,
    known_mask: ArrayLike | None = None,
    port_mask: ArrayLike | None = None,
    fill_mask: ArrayLike | None = None,
    ring_width: int = 4,
) -> FloatArray:
    """Albedo of the sphere wall from an empty-sphere frame with the laser spot on the wall.

    The wall away from the spot sees only indirect light, ``rho L_avg``; so ``rho = floor / L_avg``, with
    the floor taken as the median of wall pixels (known, not a port, not to be filled, not ``exclude``),
    which is robust to the spot's halo and to a few hot or dead pixels.

    Parameters
    ----------
    frame, solid_angle, known_mask, port_mask, fill_mask, ring_width
        As for ``average_radiance``, which gives ``L_avg``.
    exclude : array_like of bool, shape (H, W)
        The direct spot and its surroundings: left out of the floor (but counted in ``L_avg``).

    Returns
    -------
    ndarray of float64, shape () or (C,)
        ``rho`` per channel, dimensionless, in (0, 1).
    """
    values, omega = _check_frame(frame, solid_angle)
    spot = _check_mask(exclude, omega.shape, "exclude")
    port, known, fill = _masks(omega, known_mask, port_mask, fill_mask)
    wall = known & ~port & ~fill & ~spot & (omega > 0)
    if not wall.any():
        raise InputError("exclude: no wall pixel is left for the indirect floor")
    l_avg = average_radiance(
        values, omega, known_mask=known, port_mask=port, fill_mask=fill, ring_width=ring_width
    )
    floor = np.median(values[wall], axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.asarray(floor / l_avg, dtype=np.float64)
    if not np.all((rho > 0) & (rho < 1)):
        raise InputError(
            f"frame: the indirect floor over L_avg is {np.round(rho, 4).tolist()}, not an albedo in (0, 1); "
            "is the frame an empty sphere with the laser on the wall, black-subtracted and linear?"
        )
    return rho


def subtract_bounce_light(frame: ArrayLike, rho: ArrayLike, l_avg: ArrayLike) -> FloatArray:
    """Remove the uniform indirect light: ``R = L - rho L_avg`` (the paper's equation 6).

    Parameters
    ----------
    frame : array_like, shape (H, W), (H, W, C) or (P, H, W, C)
        One frame, or a stack of ``P`` frames (always 4-D: use ``C = 1`` for monochrome); not modified.
    rho : array_like, shape () or (C,)
        Wall albedo per channel, in (0, 1).
    l_avg : array_like
        Average radiance of each frame, in its units, non-negative: shape () or (C,) for one frame;
        (), (P,) or (P, C) for a stack (one value per frame, or per frame and channel).

    Returns
    -------
    ndarray of float64, shape ``frame.shape``
        The bounce-corrected radiance; negative values (noise at the floor) are kept.
    """
    values = np.asarray(frame, dtype=np.float64)
    if values.ndim not in (2, 3, 4):
        raise InputError(f"frame: expected shape (H, W), (H, W, C) or (P, H, W, C), got {values.shape}")
    if not np.all(np.isfinite(values)):
        raise InputError("frame: contains NaN or infinite values")
    channels = values.shape[-1] if values.ndim >= 3 else 1
    albedo = np.asarray(rho, dtype=np.float64)
    if albedo.shape not in ((), (channels,)) or not np.all((albedo > 0) & (albedo < 1)):
        raise InputError(
            f"rho: expected an albedo in (0, 1), one or one per channel ({channels}), got {rho!r}"
        )
    level = np.asarray(l_avg, dtype=np.float64)
    if not np.all(np.isfinite(level)) or np.any(level < 0):
        raise InputError("l_avg: must be finite and non-negative")
    if values.ndim == 4:
        frames = values.shape[0]
        if level.shape not in ((), (frames,), (frames, channels), (1, channels), (frames, 1)):
            raise InputError(
                f"l_avg: expected shape (), ({frames},) or ({frames}, {channels}), got {level.shape}"
            )
        level = level.reshape(level.shape + (1,) * (2 - level.ndim))  # -> (P or 1, C or 1)
        return values - (albedo * level)[:, None, None, :]
    if level.shape not in ((), (channels,)) or (values.ndim == 2 and level.shape != ()):
        raise InputError(f"l_avg: expected shape () or ({channels},) for one frame, got {level.shape}")
    return values - albedo * level


def fill_regions(
    target: BoolArray, source: BoolArray, ring_width: int
) -> list[tuple[slice, slice, BoolArray, BoolArray]]:
    """Each connected region (8-neighbour) of ``target``, (H, W) bool, with the ring of ``source`` pixels
    within ``ring_width`` px of it: ``(rows, cols, region, ring)``, the two masks within the region's
    bounding box ``[rows, cols]`` grown by the ring (one box per region keeps the dilation local)."""
    labels, _ = ndimage.label(target, structure=np.ones((3, 3)))
    regions = []
    for index, box in enumerate(ndimage.find_objects(labels), start=1):
        rows = slice(max(box[0].start - ring_width, 0), box[0].stop + ring_width)
        cols = slice(max(box[1].start - ring_width, 0), box[1].stop + ring_width)
        region = labels[rows, cols] == index
        ring = ndimage.binary_dilation(region, structure=np.ones((3, 3)), iterations=ring_width)
        regions.append((rows, cols, region, ring & source[rows, cols]))
    return regions


def _fill_from_rings(
    values: FloatArray,
    omega: FloatArray,
    known: BoolArray,
    port: BoolArray,
    fill: BoolArray,
    *,
    ring_width: int,
) -> FloatArray:
    """``values`` with each connected region of ``fill`` (not ports) set to its ring's solid-angle mean."""
    if isinstance(ring_width, bool) or not isinstance(ring_width, int) or ring_width < 1:
        raise InputError(f"ring_width: must be a positive number of pixels, got {ring_width!r}")
    target = fill & ~port & (omega > 0)
    out = np.where(known[(...,) + (None,) * (values.ndim - 2)], values, 0.0)
    if not target.any():
        return out
    source = known & ~port & ~target & (omega > 0)
    regions = fill_regions(target, source, ring_width)
    count = len(regions)
    for index, (rows, cols, region, ring) in enumerate(regions, start=1):
        w = omega[rows, cols][ring]
        if w.sum() <= 0:
            raise InputError(
                f"fill_mask: region {index} of {count} has no measured wall pixel within {ring_width} px "
                "to estimate it from; widen ring_width or pass fewer masked pixels"
            )
        # The median, not the mean: the ring is the indirect floor plus whatever direct light falls on it,
        # and a laser spot (or a mirror's reflection of one) in the ring would otherwise raise the fill of
        # the whole hidden region by its energy, and L_avg with it.
        level = np.median(values[rows, cols][ring], axis=0)
        block = out[rows, cols]
        block[region] = level
    return out


def _check_frame(frame: ArrayLike, solid_angle: ArrayLike) -> tuple[FloatArray, FloatArray]:
    values = np.asarray(frame, dtype=np.float64)
    if values.ndim not in (2, 3):
        raise InputError(f"frame: expected shape (H, W) or (H, W, C), got {values.shape}")
    omega = np.asarray(solid_angle, dtype=np.float64)
    if omega.shape != values.shape[:2]:
        raise InputError(f"solid_angle: expected shape {values.shape[:2]} (the frame's), got {omega.shape}")
    if not np.all(np.isfinite(values)):
        raise InputError("frame: contains NaN or infinite values")
    if not np.all(np.isfinite(omega)) or np.any(omega < 0):
        raise InputError("solid_angle: must be finite and non-negative steradians")
    total = float(omega.sum())
    if abs(total / (4.0 * math.pi) - 1.0) > SPHERE_TOLERANCE:
        raise InputError(
            f"solid_angle: sums to {total:.4f} sr, not 4 pi; the frame must hold the whole image circle "
            "(the whole sphere) for an average over the sphere"
        )
    return values, omega


def _check_mask(mask: ArrayLike, shape: tuple[int, ...], name: str) -> BoolArray:
    m = np.asarray(mask)
    if m.shape != shape:
        raise InputError(f"{name}: expected a boolean mask of shape {shape}, got {m.shape}")
    if m.dtype != np.bool_:
        raise InputError(f"{name}: expected a boolean mask, got dtype {m.dtype}")
    return m


def _masks(
    omega: FloatArray, known_mask: ArrayLike | None, port_mask: ArrayLike | None, fill_mask: ArrayLike | None
) -> tuple[BoolArray, BoolArray, BoolArray]:
    """(port, known, fill) with defaults: no port, everything known, nothing to fill; known loses fill."""
    shape = omega.shape
    port = np.zeros(shape, bool) if port_mask is None else _check_mask(port_mask, shape, "port_mask")
    known = omega > 0 if known_mask is None else _check_mask(known_mask, shape, "known_mask") & (omega > 0)
    fill = np.zeros(shape, bool) if fill_mask is None else _check_mask(fill_mask, shape, "fill_mask")
    fill = (fill | ~known) & (omega > 0)
    return port, known & ~fill, fill
