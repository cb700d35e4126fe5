"""Camera response of non-linear 8-bit cameras: recover it, invert it, and merge brackets with it.

A non-linear camera writes code ``z = f(X)`` for exposure ``X = E t`` (radiance times exposure time).
Debevec and Malik (SIGGRAPH 1997) recover ``g = ln f^-1`` from a bracket of a static scene by least squares
with a smoothness prior; OpenCV implements it as ``cv2.createCalibrateDebevec``. The inverse response
``f^-1(z) = exp(g(z))`` is known only up to one scale, which ``calibrate_response`` fixes by
``f^-1(128) = 1``.
Linear data from ``linearize`` are therefore in "code-128 units"; an absolute scale comes from calibration
(``docs/radiometry.md``).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .hdr import check_exposure_times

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
    lut = _check_response(response).astype(np.float64)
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
    merged = np.where(den > 0, num / np.where(den > 0, den, 1.0), fallback)
    return np.asarray(merged, dtype=np.float32)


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
