"""The integrating sphere's albedo and the direct-light scale, from HDR frames of the empty sphere.

With the laser on the wall of the empty sphere, a Lambertian wall with black ports (solid-angle fraction
``f``) balances exactly (``docs/radiometry.md``, "Bounce light"; the virtual stage's ``sphere_optics``):

    L(p)  = E(p) + rho L_avg                 the wall: direct spot E plus the uniform indirect floor
    L_avg = A_d + rho L_avg (1 - f)          the solid-angle mean over the sphere, ports black,

with ``A_d = (1 / 4 pi) sum E dOmega`` the mean of the direct light alone, so
``L_avg = A_d / (1 - rho (1 - f))`` and the floor is ``F = rho L_avg = rho A_d / (1 - rho (1 - f))``.
``fit_albedo`` measures, on the flat-fielded radiance, the floor ``F`` (the wall away from the spot and the
ports) and the spot's integral above it, ``D = sum_spot (L - F) dOmega = 4 pi A_d``, and returns

    rho = F / L_avg,   L_avg = D / (4 pi) + F (1 - f).

This is the ratio ``floor / L_avg`` of ``bounce_light.estimate_albedo`` with ``L_avg`` summed over the whole
sphere, except that the wall outside the spot enters at its mean level ``F`` and the ports by their exact
caps, ``f = sum (1 - cos half_angle) / 2``, instead of by counting port pixels. The pixel count is biased:
``rho_pixels = rho / (1 - rho (f_pixels - f))``, where pixel centres misdraw the caps (a few 1e-4 of the
sphere at 384 px); and summing every wall pixel adds the whole wall's noise to ``D``.

``fit_direct_scale`` turns ``D`` into the calibration file's ``radiometry.direct_scale``. A ray that meets the
wall records a reflectance function of unit integral (DESIGN "Units"), so its direct light integrates to the
scale itself: ``direct_scale = D * (reference_power / power) / gain``, DN/s at the image centre per unit
reflectance (1/sr), which is what ``Calibration.reflectance_scale`` rescales to a scan's gain and power. The
same number follows from the floor and the albedo, ``4 pi F (1 - rho (1 - f)) / rho``: identical algebra.

Measured (tests/processing/test_radiometric_fit.py, four perturbed virtual stages: albedo 0.18-0.94,
vignetting 0.05-0.38, laser at 4-8 mW referred to 3-12 mW; 8 short frames for the spot, 2 longer ones):
albedo within 0.30 % (1.4 sigma), direct scale within 0.39 % (sigma 0.20-0.29 %), both with the measured
black level and flat field. Over 40 random stages (offline) the standardised errors had rms 0.97 (albedo)
and 0.98 (direct scale), worst albedo error 1.0 %. ``uncertainty`` counts the pixel noise only, not the
errors of the flat field and black level given as inputs (on the virtual stage both are far smaller).

The spot clips at exposures that measure the floor well: the radiance must be an HDR merge
(``hdr.merge_linear``) of a bracket whose shortest exposures leave the spot unclipped.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .fisheye import FisheyeCalibration, Port, pixel_centres, port_mask, solid_angle_map, valid_mask

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class AlbedoFit:
    """The sphere's albedo and what it was computed from, per channel, shape (C,) each.

    Attributes
    ----------
    albedo : ndarray
        ``rho = F / L_avg``, dimensionless.
    l_avg : ndarray
        Solid-angle mean radiance over the whole sphere, ports black, flat-fielded (radiance units, DN/s).
    floor : ndarray
        The uniform indirect radiance ``F = rho L_avg`` of the wall away from the spot (DN/s).
    direct : ndarray
        The spot's integral above the floor, ``D = sum_spot (L - F) dOmega``, DN/s sr.
    uncertainty : ndarray
        Standard error of ``albedo`` from the pixel noise (the HDR variance and the floor's scatter).
    direct_uncertainty : ndarray
        Standard error of ``direct``, DN/s sr.
    port_fraction : float
        ``f``, the ports' share of the sphere's solid angle (their exact caps).
    floor_pixels : int
        Wall pixels that gave the floor.
    """

    albedo: FloatArray
    l_avg: FloatArray
    floor: FloatArray
    direct: FloatArray
    uncertainty: FloatArray
    direct_uncertainty: FloatArray
    port_fraction: float
    floor_pixels: int


@dataclass(frozen=True)
class DirectScaleFit:
    """``radiometry.direct_scale`` of the calibration file and its standard error, shape (C,) each.

    ``direct_scale`` is DN/s above black at the image centre per unit reflectance (1/sr), at gain 1 and
    ``reference_power_w`` of laser power.
    """

    direct_scale: FloatArray
    uncertainty: FloatArray
    reference_power_w: float


def port_fraction(ports: Sequence[Port]) -> float:
    """Fraction of the sphere's solid angle the port caps take, ``sum (1 - cos half_angle) / 2``.

    Raises ``InputError`` if two caps overlap (the sum would count the overlap twice).
    """
    for i, a in enumerate(ports):
        for b in ports[i + 1 :]:
            between = math.acos(max(-1.0, min(1.0, float(np.dot(a.direction, b.direction)))))
            if between < a.half_angle + b.half_angle:
                raise InputError(f"ports: {a.name!r} and {b.name!r} overlap; their caps must be disjoint")
    return float(sum((1.0 - math.cos(p.half_angle)) / 2.0 for p in ports))


def spot_neighbourhood(calib: FisheyeCalibration, row: float, col: float, *, radius_px: float) -> BoolArray:
    """Pixels whose centre lies within ``radius_px`` of ``(row, col)`` (continuous coordinates), (H, W)."""
    if not math.isfinite(radius_px) or radius_px <= 0:
        raise InputError(f"radius_px: must be a positive number of pixels, got {radius_px!r}")
    rows, cols = pixel_centres(calib)
    return np.asarray(np.hypot(rows - row, cols - col) <= radius_px)


def fit_albedo(
    radiance: ArrayLike,
    variance: ArrayLike,
    calib: FisheyeCalibration,
    ports: Sequence[Port],
    *,
    flat_field: ArrayLike,
    spot_mask: ArrayLike,
    clip_sigma: float = 5.0,
) -> AlbedoFit:
    """Albedo of the sphere wall from an HDR frame of the empty sphere with the laser spot on the wall.

    Parameters
    ----------
    radiance : array_like, shape (H, W, C)
        Linear radiance above black, DN/s, of one spot position (``hdr.merge_linear``); not modified.
    variance : array_like, shape (H, W, C)
        Its variance, (DN/s)^2, ``inf`` where every exposure clipped (``HdrMerge.variance``).
    calib : FisheyeCalibration
        The fisheye, for the pixels' solid angles and the port pixels.
    ports : sequence of Port
        The sphere's black ports; their pixels count as radiance 0, their caps as ``f``.
    flat_field : array_like, shape (H, W)
        Relative sensitivity of each pixel (1 at the image centre): ``flat_field_map`` of the fitted
        ``FlatFieldFit.radial``. The radiance is divided by it.
    spot_mask : array_like of bool, shape (H, W)
        The direct spot and its neighbourhood (``spot_neighbourhood``): all of the spot's light must fall
        inside, and the rest of the wall must see only the floor. Left out of the floor, integrated for ``D``.
    clip_sigma : float
        The floor is the mean of the wall pixels within this many standard deviations of their median
        (iterated): robust to hot pixels and a stray halo, unbiased for symmetric noise, and not quantised
        as the median of a single long exposure is.

    Returns
    -------
    AlbedoFit

    Raises
    ------
    InputError
        Bad shapes or values; the spot clipped in every exposure; clipped wall pixels outside the spot
        mask; no wall left for the floor; or a result outside (0, 1).
    """
    values, var, flat, spot = _check_inputs(radiance, variance, calib, flat_field, spot_mask)
    if not math.isfinite(clip_sigma) or clip_sigma < 2.0:
        raise InputError(f"clip_sigma: must be at least 2 standard deviations, got {clip_sigma!r}")
    omega = solid_angle_map(calib)
    port = port_mask(calib, list(ports)) if ports else np.zeros(omega.shape, dtype=bool)
    wall = valid_mask(calib) & ~port & (omega > 0)
    clipped = ~np.all(np.isfinite(var), axis=2) & wall
    if np.any(clipped & spot):
        raise InputError(
            f"radiance: {int(np.sum(clipped & spot))} pixels of the spot are clipped in every exposure; "
            "add a shorter exposure to the bracket"
        )
    if clipped.any():
        raise InputError(
            f"radiance: {int(clipped.sum())} wall pixels outside spot_mask are clipped in every exposure; "
            "grow spot_mask to hold the whole spot, or add a shorter exposure"
        )
    spot &= wall
    floor_region = wall & ~spot
    if not spot.any():
        raise InputError("spot_mask: selects no wall pixel (is the spot in a port or off the image circle?)")
    if floor_region.sum() < 100:
        raise InputError("spot_mask: leaves fewer than 100 wall pixels for the indirect floor")
    level = values / flat[:, :, None]
    level_var = var / (flat * flat)[:, :, None]
    floor, floor_sigma = _clipped_mean(level[floor_region], clip_sigma)
    w = omega[spot]
    spot_sum = w @ level[spot]
    spot_sum_var = (w * w) @ level_var[spot]
    spot_omega = float(w.sum())
    f = port_fraction(ports)
    direct = spot_sum - floor * spot_omega
    l_avg = direct / (4.0 * math.pi) + floor * (1.0 - f)
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = floor / l_avg
    if not np.all(np.isfinite(rho) & (rho > 0) & (rho < 1)):
        raise InputError(
            f"radiance: floor over L_avg is {np.round(rho, 4).tolist()}, not an albedo in (0, 1); is it a "
            "linear, black-subtracted HDR frame of the empty sphere with the whole spot inside spot_mask?"
        )
    # rho = F / (S / 4 pi + F q), q = 1 - f - Omega_spot / 4 pi, with the spot sum S and F independent.
    d_floor = spot_sum / (4.0 * math.pi) / l_avg**2
    d_sum = -floor / (4.0 * math.pi) / l_avg**2
    sigma = np.sqrt((d_floor * floor_sigma) ** 2 + d_sum**2 * spot_sum_var)
    return AlbedoFit(
        albedo=np.asarray(rho, dtype=np.float64),
        l_avg=np.asarray(l_avg, dtype=np.float64),
        floor=floor,
        direct=np.asarray(direct, dtype=np.float64),
        uncertainty=np.asarray(sigma, dtype=np.float64),
        direct_uncertainty=np.sqrt(spot_sum_var + (spot_omega * floor_sigma) ** 2),
        port_fraction=f,
        floor_pixels=int(floor_region.sum()),
    )


def fit_direct_scale(
    fits: AlbedoFit | Sequence[AlbedoFit], *, power_w: float, reference_power_w: float, gain: float = 1.0
) -> DirectScaleFit:
    """``radiometry.direct_scale`` from the spot integrals of ``fit_albedo``, rays that meet the wall.

    ``direct_scale = D (reference_power_w / power_w) / gain``; several fits (spot positions) are combined by
    inverse-variance weights per channel.

    Parameters
    ----------
    fits : AlbedoFit or sequence of AlbedoFit
        Fits of frames taken at the same laser power and gain.
    power_w : float
        Laser power of those frames, W.
    reference_power_w : float
        The power the calibration file refers its scale to, W.
    gain : float
        Camera gain of those frames (1 = the calibration's unit gain).

    Returns
    -------
    DirectScaleFit
    """
    items = [fits] if isinstance(fits, AlbedoFit) else list(fits)
    if not items:
        raise InputError("fits: need at least one AlbedoFit")
    for name, value in (("power_w", power_w), ("reference_power_w", reference_power_w), ("gain", gain)):
        if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
            raise InputError(f"{name}: must be a positive, finite number, got {value!r}")
    direct = np.stack([fit.direct for fit in items])
    sigma = np.stack([fit.direct_uncertainty for fit in items])
    if np.any(direct <= 0) or not np.all(np.isfinite(sigma) & (sigma > 0)):
        raise InputError("fits: every spot integral must be positive with a positive, finite uncertainty")
    weight = 1.0 / sigma**2
    mean = (weight * direct).sum(axis=0) / weight.sum(axis=0)
    factor = reference_power_w / (power_w * gain)
    return DirectScaleFit(
        direct_scale=np.asarray(mean * factor, dtype=np.float64),
        uncertainty=np.asarray(factor / np.sqrt(weight.sum(axis=0)), dtype=np.float64),
        reference_power_w=float(reference_power_w),
    )


def _clipped_mean(samples: FloatArray, clip_sigma: float) -> tuple[FloatArray, FloatArray]:
    """Per column of ``samples`` (N, C): the mean within ``clip_sigma`` std of the centre, its std error."""
    means, errors = [], []
    for column in samples.T:
        centre = float(np.median(column))
        keep = np.ones(column.shape, dtype=bool)
        for _ in range(20):
            spread = float(column[keep].std())
            new = np.abs(column - centre) <= clip_sigma * spread
            centre = float(column[new].mean())
            if np.array_equal(new, keep):
                break
            keep = new
        means.append(centre)
        errors.append(float(column[keep].std()) / math.sqrt(int(keep.sum())))
    return np.asarray(means), np.asarray(errors)


def _check_inputs(
    radiance: ArrayLike,
    variance: ArrayLike,
    calib: FisheyeCalibration,
    flat_field: ArrayLike,
    spot_mask: ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray]:
    shape = (calib.height, calib.width)
    values = np.asarray(radiance, dtype=np.float64)
    if values.ndim != 3 or values.shape[:2] != shape:
        raise InputError(f"radiance: expected shape ({shape[0]}, {shape[1]}, C), got {values.shape}")
    if not np.all(np.isfinite(values)):
        raise InputError("radiance: contains NaN or infinite values")
    var = np.asarray(variance, dtype=np.float64)
    if var.shape != values.shape:
        raise InputError(f"variance: expected the radiance's shape {values.shape}, got {var.shape}")
    if np.any(np.isnan(var)) or np.any(var < 0):
        raise InputError("variance: must be non-negative (inf where clipped), not NaN")
    flat = np.asarray(flat_field, dtype=np.float64)
    if flat.shape != shape:
        raise InputError(f"flat_field: expected shape {shape}, got {flat.shape}")
    if not np.all(np.isfinite(flat)) or np.any(flat[valid_mask(calib)] <= 0):
        raise InputError("flat_field: must be finite and positive inside the image circle")
    spot = np.asarray(spot_mask)
    if spot.shape != shape or spot.dtype != np.bool_:
        raise InputError(
            f"spot_mask: expected a boolean mask of shape {shape}, got {spot.shape} of {spot.dtype}"
        )
    return values, var, np.where(flat > 0, flat, 1.0), spot.copy()
