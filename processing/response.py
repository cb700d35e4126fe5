"""Camera response of non-linear 8-bit cameras: recover it, invert it, and merge brackets with it.

A non-linear camera writes code ``z = f(X)`` for exposure ``X = E t`` (radiance times exposure time).
Debevec and Malik (SIGGRAPH 1997) recover ``g = ln f^-1`` from a bracket of a static scene by least squares
with a smoothness prior; OpenCV implements it as ``cv2.createCalibrateDebevec``. The inverse response
``f^-1(z) = exp(g(z))`` is known only up to one scale, which ``calibrate_response`` fixes by
``f^-1(128) = 1``.
Linear data from ``linearize`` are therefore in "code-128 units"; an absolute scale comes from calibration
(``docs/radiometry.md``). ``merge_nonlinear_hdr`` is the bracket merge for noisy data (calibration and
processing use it); ``linearity_per_code`` says how well a response linearises a sweep.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .hdr import HdrMerge, check_exposure_times

FloatArray = NDArray[np.float64]

#: Number of codes of an 8-bit camera.
LEVELS = 256


def calibrate_response(
    images: ArrayLike,
    exposure_times: ArrayLike,
    *,
    samples: int = 70,
    smoothness: float = 10.0,
    random_samples: bool = False,
    mask: ArrayLike | None = None,
) -> NDArray[np.float32]:
    """Recover a camera's inverse response from a bracket of a static scene (Debevec-Malik, via OpenCV).

    Parameters
    ----------
    images : array_like of uint8, shape (K, H, W, 3)
        The same scene at ``K`` exposures, 8-bit codes; not modified.
    exposure_times : array_like, shape (K,)
        Exposure of each image, seconds; positive and finite.
    samples : int
        Pixel locations the solver uses (it solves for ``256 + samples`` unknowns).
    smoothness : float
        Weight of the second-difference prior on ``g = ln f^-1`` (OpenCV's ``lambda``).
    random_samples : bool
        Draw the locations at random instead of on a regular grid (OpenCV's ``random``).
    mask : array_like of bool, shape (H, W), optional
        Pixels the locations are drawn from (default: all), such as the lit wall of an image circle: the
        pixels outside it read black in every image and tell the solver nothing. At least ``samples``.

    Returns
    -------
    ndarray of float32, shape (256, 3)
        Inverse response per code and colour channel: linear exposure in units of the exposure that
        gives code 128 (``response[128] == 1``).
    """
    stack = _check_images(images)
    times = check_exposure_times(exposure_times, stack.shape[0])
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise InputError(f"samples: must be a positive integer, got {samples!r}")
    if not math.isfinite(smoothness) or smoothness < 0:
        raise InputError(f"smoothness: must be a finite, non-negative number, got {smoothness!r}")
    if mask is not None:
        stack = _masked_pixels(stack, mask, samples)
    calibrator = cv2.createCalibrateDebevec(samples, float(smoothness), bool(random_samples))
    # OpenCV wants a list of contiguous BGR-or-RGB images; it treats channels independently, so order is kept.
    response = calibrator.process([np.ascontiguousarray(im) for im in stack], times.astype(np.float32))
    curve = np.asarray(response, dtype=np.float64).reshape(LEVELS, 3)
    # OpenCV's own anchor is only approximately g(128) = 0 (the smoothness rows pull on it); fix the scale
    # exactly so that responses from different calibrations are comparable.
    return np.asarray(curve / curve[LEVELS // 2], dtype=np.float32)


def linearize(image: ArrayLike, response: ArrayLike) -> NDArray[np.float32]:
    """Map 8-bit codes to linear exposure through an inverse response (a look-up per channel).

    Parameters
    ----------
    image : array_like of uint8, shape (..., 3)
        Codes of one image (or a stack); not modified.
    response : array_like, shape (256, 3)
        Inverse response per code and channel, as ``calibrate_response`` returns.

    Returns
    -------
    ndarray of float32, shape ``image.shape``
        Linear exposure (response units); divide by the exposure time for radiance.
    """
    codes = np.asarray(image)
    if codes.dtype != np.uint8:
        raise InputError(f"image: expected 8-bit codes (uint8), got dtype {codes.dtype}")
    if codes.ndim < 1 or codes.shape[-1] != 3:
        raise InputError(f"image: expected colour images with 3 channels last, got shape {codes.shape}")
    lut = _check_response(response)
    channel = np.arange(3)
    out: NDArray[np.float32] = lut[codes, channel]
    return out


def merge_nonlinear(
    images: ArrayLike,
    exposure_times: ArrayLike,
    response: ArrayLike,
) -> NDArray[np.float32]:
    """Merge an 8-bit bracket into relative radiance: linearise, divide by time, average with hat weights.

    Each code ``z`` is weighted by ``min(z, 255 - z)`` (Debevec-Malik's hat): mid codes are far from the
    clip and from the dark end where an 8-bit code spans a wide range of exposure. Codes 0 and 255 carry
    no weight. Unlike Debevec-Malik, who average ``ln E``, this averages the linear values: the mean of
    linear estimates is not biased low the way a mean of logarithms is. A pixel clipped or black in every
    image takes the value of the image that clips it least:
    the shortest exposure where it is bright (a lower bound), the longest where it is dark.

    Parameters
    ----------
    images : array_like of uint8, shape (K, H, W, 3)
        The bracket; not modified.
    exposure_times : array_like, shape (K,)
        Seconds, positive and finite.
    response : array_like, shape (256, 3)
        Inverse response per code and channel.

    Returns
    -------
    ndarray of float32, shape (H, W, 3)
        Radiance in response units per second.
    """
    stack = _check_images(images)
    times = check_exposure_times(exposure_times, stack.shape[0])
    merged, _, _ = _hat_merge(stack, times, _check_response(response).astype(np.float64))
    return np.asarray(merged, dtype=np.float32)


def merge_nonlinear_hdr(
    images: ArrayLike,
    exposure_times: ArrayLike,
    response: ArrayLike,
    *,
    iterations: int = 3,
) -> HdrMerge:
    """Merge an 8-bit bracket into relative radiance with weights that do not depend on a sample's noise.

    ``merge_nonlinear``'s hat weight is the sample's own code, so where noise decides the code (the dark
    end: a few electrons of read noise span several codes, and the response cuts them off at 0) the
    samples that noise pushed up weigh the most, and the merge comes out high; on the virtual stage's
    floor, at codes 0-3 of a short exposure, by a factor of three. Here, as in ``hdr.merge_linear``, the
    weights come from the current estimate ``x`` (starting from ``merge_nonlinear``): each sample is
    weighted at its predicted code ``zp = f(x t)`` by the inverse variance of the rounding to codes,
    ``t^2 / var(zp)`` with ``var = ((f^-1(zp + 1) - f^-1(zp - 1)) / 2)^2 / 12``, times the hat
    ``min(zp, 255 - zp)`` that keeps the clip's neighbourhood out (Robertson, Borman and Stevenson, 2003,
    weight by ``t^2`` and a hat). Samples that read 255 are dropped. The variance is that of the rounding
    alone, ``sum w^2 var / t^2 / (sum w)^2``, the one noise an inverse response determines (an 8-bit
    camera's noise model is not known).

    Parameters
    ----------
    images : array_like of uint8, shape (K, H, W, 3)
        The bracket; not modified.
    exposure_times : array_like, shape (K,)
        Seconds, positive and finite.
    response : array_like, shape (256, 3)
        Inverse response per code and channel, non-decreasing.
    iterations : int
        Re-weighting passes.

    Returns
    -------
    HdrMerge
        Radiance in response units per second; its rounding variance, ``inf`` where ``clipped``;
        ``clipped`` where every sample reads 255 (the radiance is then the lower bound ``f^-1(255) / t_min``)
        or no sample lies inside (0, 255) and the shortest reads 255; ``underexposed`` where the estimate puts
        every sample at code 0 (no light the response tells from black: the longest exposure's value).
    """
    stack = _check_images(images)
    times = check_exposure_times(exposure_times, stack.shape[0])
    lut = np.maximum.accumulate(_check_response(response).astype(np.float64), axis=0)
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
        raise InputError(f"iterations: must be a positive integer, got {iterations!r}")
    index = np.arange(LEVELS)
    codes = index.astype(np.float64)
    width = (lut[np.minimum(index + 1, LEVELS - 1)] - lut[np.maximum(index - 1, 0)]) / 2.0  # one code's bin
    # A flat stretch of the response would make a weight infinite: floor the rounding at 1e-6 of the range.
    rounding = np.maximum(width**2 / 12.0, (1e-6 * lut[-1]) ** 2)  # (256, 3)
    channel = np.arange(3)
    x, seen, bright = _hat_merge(stack, times, lut)
    unclipped = stack < LEVELS - 1
    for _ in range(iterations):
        num = np.zeros(stack.shape[1:])
        den = np.zeros(stack.shape[1:])
        var = np.zeros(stack.shape[1:])
        for k, t in enumerate(times):
            predicted = np.stack([np.interp(x[..., c] * t, lut[:, c], codes) for c in channel], axis=-1)
            nearest = np.rint(predicted).astype(np.int64)
            q = rounding[nearest, channel] / (t * t)
            w = unclipped[k] * np.clip(np.minimum(predicted, LEVELS - 1 - predicted), 0.0, None) / q
            num += w * lut[stack[k], channel] / t
            den += w
            var += w * w * q
        weighted = den > 0
        safe = np.where(weighted, den, 1.0)
        x = np.where(weighted, num / safe, x)
    underexposed = ~weighted & ~np.all(~unclipped, axis=0)
    clipped = np.all(~unclipped, axis=0) | (~seen & bright)
    t_min = float(times.min())
    radiance = np.where(clipped, lut[-1] / t_min, x)
    variance = np.where(clipped, np.inf, np.where(weighted, var / (safe * safe), 0.0))
    return HdrMerge(
        radiance=np.asarray(radiance, dtype=np.float32),
        variance=np.asarray(variance, dtype=np.float32),
        clipped=clipped,
        underexposed=underexposed & ~clipped,
    )


def _hat_merge(
    stack: NDArray[np.uint8], times: FloatArray, lut: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_], NDArray[np.bool_]]:
    """``merge_nonlinear``'s merge; also where any sample lies inside (0, 255) and where the shortest is
    bright."""
    weight_of_code = np.minimum(np.arange(LEVELS), LEVELS - 1 - np.arange(LEVELS)).astype(np.float64)
    channel = np.arange(3)
    num = np.zeros(stack.shape[1:])
    den = np.zeros(stack.shape[1:])
    for k, t in enumerate(times):
        w = weight_of_code[stack[k]]
        num += w * lut[stack[k], channel] / t
        den += w
    shortest, longest = int(np.argmin(times)), int(np.argmax(times))
    bright = stack[shortest] >= LEVELS // 2
    fallback = np.where(
        bright,
        lut[stack[shortest], channel] / times[shortest],
        lut[stack[longest], channel] / times[longest],
    )
    seen = den > 0
    merged = np.where(seen, num / np.where(seen, den, 1.0), fallback)
    return merged, seen, bright


def linearity_per_code(
    images: ArrayLike,
    exposure_times: ArrayLike,
    response: ArrayLike,
    *,
    mask: ArrayLike | None = None,
) -> FloatArray:
    """How well ``response`` linearises a bracket: per code, the mean of ``f^-1(z) / (t x)`` less 1.

    ``x`` is each pixel's merged radiance (``merge_nonlinear_hdr``); a perfect response makes every sample's
    ``f^-1(z) / t`` equal to it, whatever its code and exposure. The mean is of the logarithm (symmetric in
    over and under), returned as a relative deviation.

    Parameters
    ----------
    images : array_like of uint8, shape (K, H, W, 3)
        The bracket (an exposure sweep of a static scene); not modified.
    exposure_times : array_like, shape (K,)
        Seconds, positive and finite.
    response : array_like, shape (256, 3)
        Inverse response per code and channel.
    mask : array_like of bool, shape (H, W), optional
        Pixels to use (default: all).

    Returns
    -------
    ndarray of float64, shape (256,)
        Relative deviation per code over every channel, NaN for codes no sample used has (codes 0 and 255,
        which carry no weight in the merge, are always NaN).
    """
    stack = _check_images(images)
    times = check_exposure_times(exposure_times, stack.shape[0])
    lut = _check_response(response).astype(np.float64)
    use = np.ones(stack.shape[1:3], dtype=bool) if mask is None else _check_mask(mask, stack.shape[1:3])
    pixels = stack[:, use][:, :, None]  # (K, N, 1, 3): merge only the pixels used
    merged = merge_nonlinear_hdr(pixels, times, response).radiance.astype(np.float64)[:, 0]  # (N, 3)
    sums = np.zeros(LEVELS)
    counts = np.zeros(LEVELS)
    channel = np.arange(3)
    for k, t in enumerate(times):
        z = pixels[k, :, 0]
        ok = (z > 0) & (z < LEVELS - 1) & (merged > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            log_ratio = np.log(lut[z, channel] / (t * merged))
        ok &= np.isfinite(log_ratio)
        sums += np.bincount(z[ok], weights=log_ratio[ok], minlength=LEVELS)
        counts += np.bincount(z[ok], minlength=LEVELS)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(np.expm1(sums / counts), dtype=np.float64)


def _masked_pixels(stack: NDArray[np.uint8], mask: ArrayLike, samples: int) -> NDArray[np.uint8]:
    """The pixels of ``mask`` spread evenly into a square image, (K, s, s, 3): OpenCV's grid sampler then
    draws only from them."""
    use = _check_mask(mask, stack.shape[1:3])
    index = np.flatnonzero(use)
    side = math.isqrt(index.size)
    if side * side < samples:
        raise InputError(f"mask: selects {index.size} pixels, fewer than samples ({samples})")
    chosen = index[np.linspace(0, index.size - 1, side * side).astype(np.int64)]
    flat = stack.reshape(stack.shape[0], -1, 3)[:, chosen]
    return np.ascontiguousarray(flat.reshape(stack.shape[0], side, side, 3))


def _check_mask(mask: ArrayLike, shape: tuple[int, ...]) -> NDArray[np.bool_]:
    use = np.asarray(mask)
    if use.dtype != np.bool_ or use.shape != shape:
        raise InputError(f"mask: expected booleans of shape {shape}, got {use.dtype} of shape {use.shape}")
    return use


def _check_images(images: ArrayLike) -> NDArray[np.uint8]:
    stack = np.asarray(images)
    if stack.dtype != np.uint8:
        raise InputError(f"images: expected 8-bit codes (uint8), got dtype {stack.dtype}")
    if stack.ndim != 4 or stack.shape[-1] != 3 or stack.shape[0] < 1:
        raise InputError(f"images: expected shape (K, H, W, 3) with K >= 1, got {stack.shape}")
    return stack


def _check_response(response: ArrayLike) -> NDArray[np.float32]:
    lut = np.asarray(response, dtype=np.float32)
    if lut.shape != (LEVELS, 3):
        raise InputError(f"response: expected shape (256, 3), got {lut.shape}")
    if not np.all(np.isfinite(lut)) or np.any(lut < 0):
        raise InputError("response: must be finite and non-negative")
    return lut
