"""The laser spot on the sphere wall in one fisheye frame: where it is to a small fraction of a pixel.

The beam lights a spot of a pixel or two (the 1 mm beam is far smaller than the ~10 mm of wall a pixel
sees; the lens blurs it), sitting on the sphere's uniform bounce-light floor. ``find_laser_spot`` takes
the floor as the median of the valid pixels, finds the brightest pixel, keeps its connected neighbours
above ``threshold`` of the peak (the spot's support) and returns the intensity-weighted centroid of the
floor-subtracted image over the support grown by ``margin`` pixels. A plain centroid over a window that
holds the whole spot is unbiased for a pixel-integrated spot to 0.002 px at 0.5 px rms blur, 3e-4 px at
0.6 px (the pixel box nearly cancels the sampling error); a threshold cut instead would bias it toward
the pixel centres. The window is not cut by ``threshold``, so faint wings count.

Measured (tests/processing/test_laser_spot.py): on synthetic pixel-integrated Gaussian spots of 0.5-2 px
rms with shot and read noise the error is what photon noise predicts (0.005 px rms per axis for 2e4-2e5
electrons). On the virtual stage's empty sphere (0.5 px blur; 0.3 us exposure, a peak of ~1500 of 4031 DN
per channel, 6e4 electrons in all) the centroid lies 0.003 px rms per axis from where the true ray meets
the wall: 0.0025 degrees per axis on the sphere (0.0036 rms, 0.008 max as an angle). The weighting by each
pixel's solid angle and vignetting (the camera records radiance) shifts it by < 0.003 px (about sigma^2
times the ~1 %/px gradient of those weights): no correction is needed. A clipped core costs ten times
that (0.015-0.05 degrees at 2-3x the saturating exposure), so when some channels clip and others do not,
only the unclipped ones are used (a laser is one colour: every channel sees the same spot); when all
clip the spot is flagged ``"clipped"``.

``None`` means no usable spot: the peak is within ``min_snr`` noise sigmas of the floor (the beam is
blocked, missed the port or landed in a port), the spot's window touches an invalid pixel or the frame's
edge (the image-circle rim, a port or another mask: the centroid would be cut), more than
``max_saturated`` pixels of its support are clipped, or a second spot holds more than ``max_stray`` of the
first one's light (a reflection: the spot is ambiguous).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from .errors import InputError

FloatArray = NDArray[np.float64]

EIGHT_CONNECTED = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class SpotFit:
    """A laser spot found in a fisheye frame.

    Attributes
    ----------
    row, col : float
        Centroid in continuous pixel coordinates (pixel centres at ``+0.5``, as ``processing.fisheye``).
    peak : float
        Brightest pixel above the floor, image units (channels summed).
    total : float
        Sum above the floor over the centroid window, image units.
    floor : float
        The bounce-light floor that was subtracted (median of the valid pixels), image units.
    noise : float
        Robust rms of the valid pixels about the floor, image units.
    pixels : int
        Pixels in the spot's support (above ``threshold`` of the peak).
    saturated : int
        Support pixels with a clipped channel (0 unless ``saturation`` was given).
    quality : {"good", "clipped"}
        ``"clipped"``: a few pixels of the core are saturated (at most ``max_saturated``); the centroid
        is still usable but ``total`` is low, and a shorter exposure would be better.
    """

    row: float
    col: float
    peak: float
    total: float
    floor: float
    noise: float
    pixels: int
    saturated: int
    quality: Literal["good", "clipped"]


def _as_frame(image: ArrayLike, valid: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
    """(channels (H, W, C), valid mask (H, W)) after checking shapes."""
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 2:
        img = img[:, :, None]
    if img.ndim != 3 or img.shape[2] not in (1, 3):
        raise InputError(f"image must have shape (H, W) or (H, W, 3), got {np.shape(image)}")
    mask = np.asarray(valid)
    if mask.shape != img.shape[:2]:
        raise InputError(f"valid must have shape {img.shape[:2]} (the image's rows, cols), got {mask.shape}")
    mask = mask.astype(bool) & np.all(np.isfinite(img), axis=2)
    return img, mask


def find_laser_spot(
    image: ArrayLike,
    *,
    valid: ArrayLike,
    background: ArrayLike | None = None,
    saturation: float | None = None,
    threshold: float = 0.1,
    margin: int = 2,
    min_snr: float = 10.0,
    max_saturated: int = 4,
    max_stray: float = 0.05,
) -> SpotFit | None:
    """Sub-pixel centroid of the laser spot in one black-subtracted fisheye frame.

    Parameters
    ----------
    image : array_like, shape (H, W) or (H, W, 3)
        Linear, black-level-subtracted frame; colour channels are summed.
    valid : array_like of bool, shape (H, W)
        Pixels that see the sphere wall (inside the image circle, not a port or an object).
    background : array_like, shape of ``image``, optional
        A frame without the laser (ambient light, hot pixels), subtracted first.
    saturation : float, optional
        The value a clipped channel reads, in the units of ``image`` (after black subtraction); a
        channel at or above it counts as saturated.
    threshold : float
        Fraction of the peak (above the floor) that defines the spot's support.
    margin : int
        Pixels by which the support's bounding box grows into the centroid window.
    min_snr : float
        Smallest peak, in noise sigmas above the floor, that counts as a spot.
    max_saturated : int
        Most clipped support pixels accepted (flagged ``"clipped"``); more returns None.
    max_stray : float
        Largest light, as a fraction of the spot's, allowed in other bright blobs.

    Returns
    -------
    SpotFit or None
        None when there is no usable spot (see the module docstring).
    """
    if not 0.0 < threshold < 1.0:
        raise InputError(f"threshold must be a fraction of the peak in (0, 1), got {threshold}")
    if margin < 0:
        raise InputError(f"margin must be a whole number of pixels >= 0, got {margin}")
    raw, mask = _as_frame(image, valid)
    channels = raw
    if background is not None:
        back = np.asarray(background, dtype=np.float64)
        if back.shape != np.shape(image):
            raise InputError(f"background must have the image's shape {np.shape(image)}, got {back.shape}")
        channels = raw - back.reshape(raw.shape)
    total_image = channels.sum(axis=2)
    if not mask.any():
        raise InputError("valid has no pixels: nothing to search")
    values = total_image[mask]
    floor = float(np.median(values))
    noise = 1.4826 * float(np.median(np.abs(values - floor)))
    if noise == 0.0:  # integer frames with sub-DN noise: use the spread of the lower half instead
        noise = float(np.std(values[values <= floor])) or 1e-12
    signal = np.where(mask, total_image - floor, -np.inf)
    peak_index = np.unravel_index(int(np.argmax(signal)), signal.shape)
    peak = float(signal[peak_index])
    if not math.isfinite(peak) or peak < min_snr * noise:
        return None
    # Above 3 sigma, so that a faint spot's support does not wander off into the noise.
    labels, _ = ndimage.label(signal > max(threshold * peak, 3.0 * noise), structure=EIGHT_CONNECTED)
    support = labels == labels[peak_index]
    rows, cols = np.nonzero(support)
    height, width = signal.shape
    r0, r1 = int(rows.min()) - margin, int(rows.max()) + margin + 1
    c0, c1 = int(cols.min()) - margin, int(cols.max()) + margin + 1
    if r0 < 0 or c0 < 0 or r1 > height or c1 > width or not mask[r0:r1, c0:c1].all():
        return None  # cut by the rim, a port or the frame's edge
    window = signal[r0:r1, c0:c1]
    total = float(window.sum())
    stray = (signal > max(threshold * peak, min_snr * noise)) & ~support
    if stray.any() and signal[stray].sum() > max_stray * total:
        return None
    rr, cc = np.mgrid[r0:r1, c0:c1]
    weights, saturated = window, 0
    quality: Literal["good", "clipped"] = "good"
    if saturation is not None:
        clipped = raw[r0:r1, c0:c1] >= saturation  # (h, w, C): the frame as read, before background
        saturated = int(np.count_nonzero(np.any(clipped, axis=2) & support[r0:r1, c0:c1]))
        clean = ~np.any(clipped, axis=(0, 1))
        if saturated and clean.any():
            # One laser line: every channel sees the same spot, so the unclipped ones give its centroid.
            part = channels[:, :, clean].sum(axis=2)
            weights = part[r0:r1, c0:c1] - float(np.median(part[mask]))
        elif saturated > max_saturated:
            return None
        elif saturated:
            quality = "clipped"
    weight = float(weights.sum())
    return SpotFit(
        row=float((weights * (rr + 0.5)).sum() / weight),
        col=float((weights * (cc + 0.5)).sum() / weight),
        peak=peak,
        total=total,
        floor=floor,
        noise=noise,
        pixels=int(support.sum()),
        saturated=saturated,
        quality=quality,
    )
