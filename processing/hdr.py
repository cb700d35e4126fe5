"""HDR merge of exposure brackets from a linear raw sensor, weighted by its noise model.

A raw sample of a pixel with radiance ``x`` (DN per second above black) taken with exposure ``t`` is
``d = black + n / g + e``: ``n`` photo-electrons, Poisson with mean ``x t g`` (``g`` = gain in electrons
per DN), and ``e`` the read noise, zero mean with variance ``sigma_r^2`` DN^2, to which the DN rounding adds
``1/12`` DN^2. Each unclipped sample gives an unbiased estimate ``y = (d - black) / t`` of ``x`` with

    var(y) = (x t / g + sigma_r^2 + 1/12) / t^2        [(DN/s)^2]

and the maximum-likelihood combination (Gaussian approximation) weights each
sample by ``1 / var(y)``. The weights depend on ``x`` through the shot noise, so they are evaluated at the
current estimate and iterated, which makes the merge unbiased only approximately near the
shot-noise/read-noise crossover, as in Granados, Ajdin, Wand, Theobalt, Seidel and Lensch, "Optimal HDR
reconstruction with linear digital cameras", CVPR 2010.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError

FloatArray = NDArray[np.float64]

#: Variance of rounding to whole DN (uniform on one DN), DN^2.
QUANTISATION_VARIANCE = 1.0 / 12.0


@dataclass(frozen=True)
class HdrMerge:
    """The merged radiance of one bracket and what is known about its quality.

    All arrays have the shape of one frame, ``(H, W)`` or ``(H, W, C)``.

    Attributes
    ----------
    radiance : ndarray of float32
        Estimated radiance in DN per second above black (linear). Where ``clipped``, the lower bound
        ``(saturation - black_level) / min(exposure_times)``.
    variance : ndarray of float32
        Predicted variance of ``radiance`` under the noise model, (DN/s)^2; ``inf`` where ``clipped``.
    clipped : ndarray of bool
        Saturated in every exposure: ``radiance`` is only a lower bound.
    underexposed : ndarray of bool
        Below the noise floor in every exposure: ``radiance`` is dominated by read noise.
    """

    radiance: NDArray[np.float32]
    variance: NDArray[np.float32]
    clipped: NDArray[np.bool_]
    underexposed: NDArray[np.bool_]


def merge_linear(
    frames: ArrayLike,
    exposure_times: ArrayLike,
    *,
    black_level: float,
    saturation: float,
    gain: float,
    read_noise: float,
    iterations: int = 4,
    headroom_sigma: float = 4.0,
    floor_snr: float = 3.0,
) -> HdrMerge:
    """Merge a bracket of linear raw frames into radiance with maximum-likelihood weights.

    Parameters
    ----------
    frames : array_like, shape (K, H, W) or (K, H, W, C)
        Raw values in DN (unsigned integers or floats), one frame per exposure; not modified.
    exposure_times : array_like, shape (K,)
        Exposure of each frame, seconds; positive and finite.
    black_level : float
        Raw value of zero light, DN.
    saturation : float
        Raw level at and above which a value is clipped, DN. Must exceed ``black_level``.
    gain : float
        Electrons per DN; sets the shot noise ``x t / gain`` DN^2 of a sample.
    read_noise : float
        Read noise, DN rms; rounding adds ``1/12`` DN^2 to its square.
    iterations : int
        Re-weighting passes with the current estimate; the first estimate uses read-noise-only weights.
    headroom_sigma : float
        A sample is also dropped when the current estimate predicts it within this many standard deviations
        of ``saturation``. Dropping only the samples that *are* clipped would keep the ones that happened
        to fall below the clip and bias the merge low near saturation; deciding from the estimate does not
        depend on that sample's own noise.
    floor_snr : float
        A sample is below the noise floor when ``d - black < floor_snr * sqrt(read_noise^2 + 1/12)``.

    Returns
    -------
    HdrMerge
        Radiance (DN/s), its predicted variance, and the clipped and underexposed masks.

    Notes
    -----
    Negative estimates in the dark are kept: clamping them at zero would bias the merge up. Pixels whose
    every exposure is clipped get the lower bound ``(saturation - black_level) / t_min``.

    Examples
    --------
    >>> frames = np.array([[[164.0]], [[1064.0]]])  # 1000 DN/s in 0.1 s and 1 s, black 64
    >>> m = merge_linear(frames, [0.1, 1.0], black_level=64, saturation=4095, gain=2.0, read_noise=2.0)
    >>> float(m.radiance[0, 0])
    1000.0
    """
    raw = _check_frames(frames)
    times = check_exposure_times(exposure_times, raw.shape[0])
    _check_scalars(
        black_level=black_level,
        saturation=saturation,
        gain=gain,
        read_noise=read_noise,
        iterations=iterations,
        headroom_sigma=headroom_sigma,
        floor_snr=floor_snr,
    )

    s2 = read_noise * read_noise + QUANTISATION_VARIANCE  # per-sample noise that does not grow with light
    full = saturation - black_level  # headroom above black, DN
    unclipped = [np.asarray(raw[k] < saturation) for k in range(raw.shape[0])]

    def sample(k: int) -> FloatArray:
        # One exposure at a time, so a merge needs a few frame-sized float64 buffers, not K of them.
        y: FloatArray = (np.asarray(raw[k], dtype=np.float64) - black_level) / times[k]
        return y

    # Start from read-noise-only weights (t^2 / s2): unbiased, and good where read noise dominates.
    num = np.zeros(raw.shape[1:])
    den = np.zeros(raw.shape[1:])
    for k, t in enumerate(times):
        w = unclipped[k] * (t * t)
        num += w * sample(k)
        den += w
    clipped = den == 0
    x = np.where(clipped, 0.0, num / np.where(clipped, 1.0, den))

    for _ in range(iterations):
        x, den = _reweighted(
            x, sample, unclipped, times, s2=s2, gain=gain, full=full, headroom=headroom_sigma
        )

    floor = floor_snr * math.sqrt(s2)
    underexposed = np.ones(raw.shape[1:], dtype=bool)
    for k in range(raw.shape[0]):
        underexposed &= np.asarray(raw[k], dtype=np.float64) - black_level < floor

    t_min = float(times.min())
    radiance = np.where(clipped, full / t_min, x)
    with np.errstate(divide="ignore"):
        variance = np.where(clipped, np.inf, 1.0 / den)
    return HdrMerge(
        radiance=radiance.astype(np.float32),
        variance=variance.astype(np.float32),
        clipped=clipped,
        underexposed=underexposed & ~clipped,
    )


def _reweighted(
    x: FloatArray,
    sample: Callable[[int], FloatArray],
    unclipped: list[NDArray[np.bool_]],
    times: FloatArray,
    *,
    s2: float,
    gain: float,
    full: float,
    headroom: float,
) -> tuple[FloatArray, FloatArray]:
    """One ML pass with weights ``1 / var(y_k)`` at the estimate ``x``: the new estimate, sum of weights."""
    xp = np.maximum(x, 0.0)  # shot noise of a negative estimate is zero, not negative
    num = np.zeros_like(x)
    den = np.zeros_like(x)
    num_any = np.zeros_like(x)  # same without the headroom rule, for pixels it would leave empty
    den_any = np.zeros_like(x)
    for k, t in enumerate(times):
        mean_dn = xp * t
        var_dn = mean_dn / gain + s2
        w_any = unclipped[k] * (t * t / var_dn)
        w = np.where(mean_dn + headroom * np.sqrt(var_dn) < full, w_any, 0.0)
        y = sample(k)
        num += w * y
        den += w
        num_any += w_any * y
        den_any += w_any
    # Where the estimate puts even the shortest unclipped sample near the clip, that sample is all there is.
    empty = den == 0
    num = np.where(empty, num_any, num)
    den = np.where(empty, den_any, den)
    safe = np.where(den > 0, den, 1.0)
    return np.where(den > 0, num / safe, x), den


def _check_frames(frames: ArrayLike) -> NDArray[np.generic]:
    raw = np.asarray(frames)
    if raw.dtype == np.bool_ or not (
        np.issubdtype(raw.dtype, np.integer) or np.issubdtype(raw.dtype, np.floating)
    ):
        raise InputError(f"frames: expected raw values in DN (integers or floats), got dtype {raw.dtype}")
    if raw.ndim not in (3, 4):
        raise InputError(f"frames: expected shape (K, H, W) or (K, H, W, C), got {raw.shape}")
    if raw.shape[0] < 1:
        raise InputError("frames: need at least one exposure, got 0")
    if np.issubdtype(raw.dtype, np.floating) and not np.all(np.isfinite(raw)):
        raise InputError("frames: contain NaN or infinite values; raw data must be finite")
    return raw


def check_exposure_times(exposure_times: ArrayLike, count: int) -> FloatArray:
    """``exposure_times`` as float64 ``(count,)`` seconds; :class:`InputError` unless positive and finite."""
    times = np.asarray(exposure_times, dtype=np.float64)
    if times.shape != (count,):
        raise InputError(f"exposure_times: one time per frame, shape ({count},), got {times.shape}")
    if not np.all(np.isfinite(times)) or np.any(times <= 0):
        raise InputError(f"exposure_times: must be positive, finite seconds, got {times.tolist()}")
    return times


def _check_scalars(
    *,
    black_level: float,
    saturation: float,
    gain: float,
    read_noise: float,
    iterations: int,
    headroom_sigma: float,
    floor_snr: float,
) -> None:
    for name, value in (
        ("black_level", black_level),
        ("saturation", saturation),
        ("gain", gain),
        ("read_noise", read_noise),
        ("headroom_sigma", headroom_sigma),
        ("floor_snr", floor_snr),
    ):
        if not isinstance(value, int | float | np.integer | np.floating) or not math.isfinite(value):
            raise InputError(f"{name}: must be a finite number, got {value!r}")
    if saturation <= black_level:
        raise InputError(f"saturation: must exceed black_level ({black_level} DN), got {saturation} DN")
    if gain <= 0:
        raise InputError(f"gain: must be positive electrons per DN, got {gain}")
    for name, value in (
        ("read_noise", read_noise),
        ("headroom_sigma", headroom_sigma),
        ("floor_snr", floor_snr),
    ):
        if value < 0:
            raise InputError(f"{name}: must not be negative, got {value}")
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
        raise InputError(f"iterations: must be a positive integer, got {iterations!r}")


def subtract_dark(
    frames: ArrayLike, dark: ArrayLike, *, black_level: float, saturation: float
) -> NDArray[np.float32]:
    """Raw frames with a measured dark frame in place of the uniform black level, ready for ``merge_linear``.

    Each sample becomes ``d - dark + black_level``: the per-pixel offset (black level, fixed pattern, dark
    current of that exposure) is replaced by the uniform ``black_level`` that ``merge_linear`` subtracts.
    The clip decision stays with the raw value: a sample at or above ``saturation`` reads ``saturation``,
    and no unclipped sample is pushed to or above it by the correction.

    Parameters
    ----------
    frames : array_like, shape (K, H, W) or (K, H, W, C)
        Raw values in DN, one frame per exposure; not modified.
    dark : array_like, shape (K, H, W) or (K, H, W, C), or broadcastable to ``frames``
        The laser-off frame of each exposure (the mean of several, in DN).
    black_level, saturation : float
        As for ``merge_linear``, DN.

    Returns
    -------
    ndarray of float32, shape ``frames.shape``
        Raw values in DN for ``merge_linear(..., black_level=black_level, saturation=saturation)``.
    """
    raw = _check_frames(frames)
    offset = np.asarray(dark, dtype=np.float32)
    try:
        fits = np.broadcast_shapes(offset.shape, raw.shape) == raw.shape
    except ValueError:
        fits = False
    if not fits:
        raise InputError(f"dark: shape {offset.shape} does not match the frames' {raw.shape}")
    if not np.all(np.isfinite(offset)):
        raise InputError("dark: contains NaN or infinite values")
    if not saturation > black_level:
        raise InputError(f"saturation: must exceed black_level ({black_level} DN), got {saturation} DN")
    corrected = raw.astype(np.float32) - offset + np.float32(black_level)
    below = np.nextafter(np.float32(saturation), np.float32(0.0))
    np.minimum(corrected, below, out=corrected)
    corrected[np.greater_equal(raw, saturation)] = np.float32(saturation)
    return corrected
