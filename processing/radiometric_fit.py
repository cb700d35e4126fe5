"""Camera radiometry from calibration frames: the black level and read noise, and the flat field.

Both are measured inside the empty integrating sphere, so no reference target is needed:

- **Black level** (``black_level``): laser-off frames read ``black + read noise`` everywhere. The level is a
  sigma-clipped mean (``clip_sigma`` standard deviations about the median, iterated), not a median: the raw
  values are whole DN, and with ~0.6 DN of read noise the median of a frame is an integer (biased by up to
  0.5 DN for a non-integer level) and its MAD is 0. Symmetric clipping of symmetric noise leaves the mean
  unbiased and drops hot pixels and cosmic-ray hits. The read noise is frame-to-frame (temporal), so that a
  fixed pattern is not counted as noise, with the rounding's ``1/12`` DN^2 taken out (Sheppard's
  correction): it is the ``sigma_r`` of the HDR noise model in ``docs/radiometry.md``, to which
  ``merge_linear`` adds ``1/12`` back.
- **Flat field** (``fit_flat_field``): the indirect light of an ideal Lambertian sphere is uniform, so away
  from the laser spot and the ports a frame is the camera's relative sensitivity times one constant per
  channel. The fit is the form the calibration file holds, ``V = 1 - sum_k c_k r2^k`` with
  ``r2 = ((col + 0.5 - cx)^2 + (row + 0.5 - cy)^2) / R^2`` (``flat_field_map``, identical to
  ``Calibration.flat_field_map``): weighted least squares with the per-frame, per-channel levels eliminated
  (variable projection), weights ``1 / (level V)`` for shot-noise-limited pixels, one pass of outlier
  rejection.

Measured (tests/processing/test_radiometric_fit.py, four perturbed virtual stages: 384 px, 0.6 DN read
noise, black 24-180 DN, vignetting 0.05-0.38): black level within 0.0011 DN (sigma 0.0006), the read
noise's variance equal to that of rounded Gaussian noise to its 5-sigma bound (Sheppard's ``1/12`` leaves
the reported ``noise_dn`` 0.17 % low at 0.6 DN, and exact for the ``merge_linear`` model, which adds ``1/12``
back); flat field ``c_1`` within 7e-5 (1.5 sigma of 4-6e-5) from two frames, sensitivity within 7e-5
everywhere on the wall, residuals equal to the predicted shot and read noise within 2 %.

Non-linear 8-bit cameras need their response first: ``response.calibrate_response`` takes an exposure sweep
of the lit empty sphere as it is (no wrapper is needed: the uniform floor seen at many exposures spans the
codes), and ``response.linearize`` turns the frames into linear values for ``fit_flat_field``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize

from .errors import InputError
from .fisheye import FisheyeCalibration, pixel_centres, valid_mask
from .hdr import QUANTISATION_VARIANCE

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Largest fraction of dark samples at code 0 before the black level counts as clipped (unmeasurable).
MAX_CLIPPED_DARK = 1e-3
#: Lowest relative sensitivity a fitted flat field may reach over the pixels it was fitted to.
MIN_SENSITIVITY = 0.05


@dataclass(frozen=True)
class BlackLevel:
    """The camera's black level and read noise from laser-off frames.

    Attributes
    ----------
    dn : float
        Black level, DN: the mean of ``per_channel`` (the calibration file's ``camera.black_level_dn``).
    per_channel : ndarray of float64, shape (C,)
        Sigma-clipped mean raw value of each channel, DN.
    noise_dn : float
        Read noise, DN rms, frame to frame, rounding removed (``camera.read_noise_dn``); rms over channels.
    fixed_pattern_dn : float
        Rms of the pixels' own levels about the black level beyond what the read noise explains, DN:
        large values call for ``hdr.subtract_dark`` with a dark frame instead of one level.
    uncertainty_dn : float
        Standard error of ``dn``, DN.
    """

    dn: float
    per_channel: FloatArray
    noise_dn: float
    fixed_pattern_dn: float
    uncertainty_dn: float


def black_level(
    dark_frames: ArrayLike, *, mask: ArrayLike | None = None, clip_sigma: float = 5.0
) -> BlackLevel:
    """Black level and read noise of a camera from frames taken with no light (laser off).

    Parameters
    ----------
    dark_frames : array_like, shape (D, H, W, C)
        Raw frames in DN, black level included (use ``C = 1`` for a monochrome camera); not modified.
        Two or more frames give the temporal read noise; a single frame gives the spatial spread instead.
    mask : array_like of bool, shape (H, W), optional
        Pixels to use; default all pixels (without light, those outside the image circle read the same).
    clip_sigma : float
        Samples further than this many standard deviations from the centre are dropped (iterated).

    Returns
    -------
    BlackLevel

    Raises
    ------
    InputError
        Bad shapes, no pixel to use, or a dark distribution clipped at code 0 (the black level sits at
        the ADC's floor, as in 8-bit cameras, whose response starts at code 0: there it is 0 by definition).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> dark = np.round(64.3 + 2.0 * rng.standard_normal((2, 64, 64, 3)))
    >>> level = black_level(dark)
    >>> round(level.dn, 1), round(level.noise_dn, 1)
    (64.3, 2.0)
    """
    raw = np.asarray(dark_frames)
    if raw.ndim != 4 or raw.shape[0] < 1:
        raise InputError(f"dark_frames: expected shape (D, H, W, C) with D >= 1, got {raw.shape}")
    if not (np.issubdtype(raw.dtype, np.integer) or np.issubdtype(raw.dtype, np.floating)):
        raise InputError(f"dark_frames: expected raw values in DN, got dtype {raw.dtype}")
    if not math.isfinite(clip_sigma) or clip_sigma < 2.0:
        raise InputError(f"clip_sigma: must be at least 2 standard deviations, got {clip_sigma!r}")
    use = np.ones(raw.shape[1:3], dtype=bool) if mask is None else _mask(mask, raw.shape[1:3], "mask")
    if not use.any():
        raise InputError("mask: selects no pixel")
    count = raw.shape[0]
    levels, temporal, spatial, errors = [], [], [], []
    for channel in range(raw.shape[3]):
        samples = raw[:, use, channel].astype(np.float64)  # (D, N)
        if not np.all(np.isfinite(samples)):
            raise InputError("dark_frames: contain NaN or infinite values")
        if np.mean(samples <= 0) > MAX_CLIPPED_DARK:
            raise InputError(
                f"dark_frames: {np.mean(samples <= 0):.1%} of channel {channel}'s samples read 0 or less: "
                "the dark level is clipped at the ADC's floor and cannot be measured (8-bit cameras have "
                "black 0)"
            )
        keep = _sigma_clip(samples, clip_sigma)
        levels.append(float(samples[keep].mean()))
        whole = keep.all(axis=0)  # pixels none of whose samples was clipped
        if not whole.any():
            raise InputError(f"dark_frames: channel {channel} has no pixel left after clipping outliers")
        pixel_means = samples[:, whole].mean(axis=0)
        if count > 1:
            deviation = samples[:, whole] - pixel_means
            variance = float(np.sum(deviation**2) / (whole.sum() * (count - 1)))
        else:
            variance = float(samples[keep].var())
        temporal.append(variance)
        spatial.append(float(pixel_means.var()) - variance / count)
        errors.append(float(pixel_means.std()) / math.sqrt(whole.sum()))
    per_channel = np.asarray(levels)
    read = [max(v - QUANTISATION_VARIANCE, 0.0) for v in temporal]
    return BlackLevel(
        dn=float(per_channel.mean()),
        per_channel=per_channel,
        noise_dn=math.sqrt(float(np.mean(read))),
        fixed_pattern_dn=math.sqrt(max(float(np.mean(spatial)), 0.0)) if count > 1 else 0.0,
        uncertainty_dn=math.sqrt(float(np.sum(np.square(errors)))) / len(errors),
    )


def _sigma_clip(samples: FloatArray, clip_sigma: float) -> BoolArray:
    """Samples within ``clip_sigma`` standard deviations of the centre (the median, then the clipped mean)."""
    keep = np.ones(samples.shape, dtype=bool)
    centre = float(np.median(samples))
    for _ in range(20):
        kept = samples[keep]
        spread = float(kept.std())
        new = np.abs(samples - centre) <= clip_sigma * spread
        centre = float(samples[new].mean())
        if np.array_equal(new, keep):
            break
        keep = new
    return keep


@dataclass(frozen=True)
class FlatFieldFit:
    """The camera's relative sensitivity fitted to frames of the evenly lit sphere.

    Attributes
    ----------
    radial : tuple of float
        ``c_k`` of ``V = 1 - sum_k c_k r2^k`` (the calibration file's ``flat_field.radial``).
    uncertainty : tuple of float
        Standard error of each ``c_k``, from the fit's covariance scaled by its residuals.
    level : ndarray of float64, shape (K, C)
        Fitted level of each frame and channel at ``V = 1`` (the image-circle centre), the frames' units.
    residual_rel : float
        Rms of ``image / (level V) - 1`` over the pixels kept: the pixel noise plus whatever the form misses.
    pixels : int
        Samples (pixels times channels times frames) the fit kept.
    """

    radial: tuple[float, ...]
    uncertainty: tuple[float, ...]
    level: FloatArray
    residual_rel: float
    pixels: int


def normalized_radius_squared(calib: FisheyeCalibration) -> FloatArray:
    """``r2`` of every pixel centre, shape (H, W): squared distance from the circle's centre over ``R^2``."""
    rows, cols = pixel_centres(calib)
    return np.asarray(((cols - calib.cx) ** 2 + (rows - calib.cy) ** 2) / calib.radius**2)


def flat_field_map(calib: FisheyeCalibration, radial: tuple[float, ...] | list[float]) -> FloatArray:
    """Relative sensitivity ``1 - sum_k c_k r2^k`` of every pixel, shape (H, W), clipped below at 1e-6.

    The same map as ``Calibration.flat_field_map`` for a calibration with this fisheye and ``radial``.
    """
    r2 = normalized_radius_squared(calib)
    value = np.ones_like(r2)
    for k, c in enumerate(radial, start=1):
        value -= float(c) * r2**k
    return np.asarray(np.clip(value, 1e-6, None), dtype=np.float64)


def fit_flat_field(
    image: ArrayLike,
    calib: FisheyeCalibration,
    *,
    mask: ArrayLike,
    saturation: float,
    terms: int = 1,
    clip_sigma: float = 5.0,
) -> FlatFieldFit:
    """Fit the flat field ``V = 1 - sum_k c_k r2^k`` to frames of the evenly lit empty sphere.

    Parameters
    ----------
    image : array_like, shape (H, W, C) or (K, H, W, C)
        One or ``K`` linear, black-subtracted frames of the empty sphere with the laser on the wall
        (``C = 1`` for monochrome); not modified. Frames may differ in exposure, power or spot position.
    calib : FisheyeCalibration
        The image circle, which defines ``r2``.
    mask : array_like of bool, shape (H, W) or (K, H, W)
        Pixels that see only the uniform indirect light: no port, no laser spot or its neighbourhood
        (one mask for all frames, or one per frame). Pixels outside the image circle are dropped.
    saturation : float
        The value a clipped sample reads in the frames' units (the raw clip level minus the black level
        for raw frames; ``math.inf`` for merged data that cannot clip). A masked sample at or above it is
        an error: a clipped floor would flatten the fitted fall-off.
    terms : int
        Number of coefficients ``c_k``, 1 to 3.
    clip_sigma : float
        After a first fit, samples further than this many robust standard deviations from it are dropped.

    Returns
    -------
    FlatFieldFit

    Raises
    ------
    InputError
        Bad shapes or options, clipped samples, too few pixels, or a fit whose sensitivity falls below 5 %
        over the pixels.
    """
    frames = np.asarray(image, dtype=np.float64)
    if frames.ndim == 3:
        frames = frames[None]
    if frames.ndim != 4 or frames.shape[1:3] != (calib.height, calib.width):
        raise InputError(
            f"image: expected shape (H, W, C) or (K, H, W, C) with (H, W) = ({calib.height}, "
            f"{calib.width}) of the fisheye calibration, got {np.shape(image)}"
        )
    if not np.all(np.isfinite(frames)):
        raise InputError("image: contains NaN or infinite values")
    if isinstance(terms, bool) or not isinstance(terms, int) or not 1 <= terms <= 3:
        raise InputError(f"terms: must be 1, 2 or 3 coefficients, got {terms!r}")
    if not math.isfinite(clip_sigma) or clip_sigma < 2.0:
        raise InputError(f"clip_sigma: must be at least 2 standard deviations, got {clip_sigma!r}")
    use = np.asarray(mask)
    if use.dtype != np.bool_ or use.shape not in (frames.shape[1:3], frames.shape[:3]):
        raise InputError(
            f"mask: expected a boolean mask of shape {frames.shape[1:3]} or {frames.shape[:3]}, got "
            f"{use.shape} of dtype {use.dtype}"
        )
    use = np.broadcast_to(use, frames.shape[:3]) & valid_mask(calib)
    r2_map = normalized_radius_squared(calib)
    channels = frames.shape[3]
    values = np.concatenate([frames[k][use[k]].T.ravel() for k in range(frames.shape[0])])
    r2 = np.concatenate([np.tile(r2_map[use[k]], channels) for k in range(frames.shape[0])])
    group = np.concatenate(
        [np.repeat(np.arange(channels) + k * channels, use[k].sum()) for k in range(frames.shape[0])]
    )
    groups = frames.shape[0] * channels
    _check_unclipped(values, saturation)
    if values.size < 10 * (groups + terms) or np.ptp(r2) < 0.05:
        raise InputError("mask: too few pixels, or too narrow a range of radii, to fit the flat field")
    keep = np.ones(values.size, dtype=bool)
    weight = np.ones(values.size)
    coefficients = np.zeros(terms)
    for stage in range(3):
        fit = _fit_radial(
            values=values[keep],
            r2=r2[keep],
            group=group[keep],
            groups=groups,
            weight=weight[keep],
            start=coefficients,
        )
        coefficients = np.asarray(fit.x, dtype=np.float64)
        level = _levels(
            values=values,
            r2=r2,
            group=group,
            groups=groups,
            weight=weight,
            coefficients=coefficients,
            keep=keep,
        )
        model = level[group] * _sensitivity(r2, coefficients)
        if np.any(level <= 0) or np.any(model[keep] <= MIN_SENSITIVITY * level[group][keep]):
            raise InputError(
                "image: the fitted flat field is not positive over the masked pixels; are the frames "
                "black-subtracted frames of the lit empty sphere, with the spot and the ports masked out?"
            )
        weight = 1.0 / model  # shot noise: variance proportional to the expected value
        if stage == 0:
            scaled = (values - model) * np.sqrt(weight)
            spread = 1.4826 * float(np.median(np.abs(scaled - np.median(scaled))))
            keep = np.abs(scaled) <= clip_sigma * max(spread, 1e-300)
            if keep.sum() < 10 * (groups + terms):
                raise InputError("image: too few samples agree with a smooth flat field; is the mask right?")
    dof = max(int(keep.sum()) - groups - terms, 1)
    jac = np.asarray(fit.jac, dtype=np.float64)
    s2 = 2.0 * float(fit.cost) / dof
    covariance = np.linalg.pinv(jac.T @ jac) * s2
    relative = values[keep] / model[keep] - 1.0
    return FlatFieldFit(
        radial=tuple(float(c) for c in coefficients),
        uncertainty=tuple(float(math.sqrt(max(v, 0.0))) for v in np.diag(covariance)),
        level=level.reshape(frames.shape[0], channels),
        residual_rel=float(np.sqrt(np.mean(relative**2))),
        pixels=int(keep.sum()),
    )


def _check_unclipped(values: FloatArray, saturation: float) -> None:
    """``InputError`` unless ``saturation`` is a positive clip level that no masked sample reaches."""
    if (
        isinstance(saturation, bool)
        or not isinstance(saturation, int | float | np.integer | np.floating)
        or not saturation > 0
    ):
        raise InputError(f"saturation: must be a positive clip level (math.inf if none), got {saturation!r}")
    clipped = int(np.sum(values >= saturation))
    if clipped:
        raise InputError(
            f"image: {clipped} masked samples are clipped (>= {saturation:g}); take the flat field at a "
            "shorter exposure, or mask the clipped pixels out"
        )


def _sensitivity(r2: FloatArray, coefficients: FloatArray) -> FloatArray:
    value = np.ones_like(r2)
    for k, c in enumerate(coefficients, start=1):
        value -= c * r2**k
    return value


def _levels(
    *,
    values: FloatArray,
    r2: FloatArray,
    group: NDArray[np.intp],
    groups: int,
    weight: FloatArray,
    coefficients: FloatArray,
    keep: BoolArray,
) -> FloatArray:
    """Weighted least-squares level of each group for the sensitivity ``coefficients`` give."""
    v = _sensitivity(r2, coefficients)
    w = np.where(keep, weight, 0.0)
    num = np.bincount(group, weights=w * values * v, minlength=groups)
    den = np.bincount(group, weights=w * v * v, minlength=groups)
    return np.asarray(num / np.where(den > 0, den, 1.0))


def _fit_radial(
    *,
    values: FloatArray,
    r2: FloatArray,
    group: NDArray[np.intp],
    groups: int,
    weight: FloatArray,
    start: FloatArray,
) -> optimize.OptimizeResult:
    """Least squares over the ``c_k`` alone, each group's level in closed form (variable projection)."""
    root_w = np.sqrt(weight)
    keep = np.ones(values.size, dtype=bool)

    def residuals(c: FloatArray) -> FloatArray:
        level = _levels(
            values=values, r2=r2, group=group, groups=groups, weight=weight, coefficients=c, keep=keep
        )
        return np.asarray(root_w * (values - level[group] * _sensitivity(r2, c)))

    return optimize.least_squares(residuals, start, method="lm", x_scale=1.0)


def _mask(mask: ArrayLike, shape: tuple[int, ...], name: str) -> BoolArray:
    m = np.asarray(mask)
    if m.shape != shape or m.dtype != np.bool_:
        raise InputError(
            f"{name}: expected a boolean mask of shape {shape}, got {m.shape} of dtype {m.dtype}"
        )
    return m
