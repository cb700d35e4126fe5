"""Display encodings of linear radiance: exposure in EV, the sRGB transfer curve and a filmic curve, for PNG
output and the preview (the GPU's ``resources/shaders/tonemap.frag`` computes the same curves)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError


def srgb_encode(linear: ArrayLike) -> NDArray[np.float64]:
    """sRGB encoding (IEC 61966-2-1) of linear values in [0, 1]; values outside are clipped."""
    x = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def srgb_decode(encoded: ArrayLike) -> NDArray[np.float64]:
    """Inverse of ``srgb_encode``: sRGB-encoded values in [0, 1] to linear."""
    y = np.clip(np.asarray(encoded, dtype=np.float64), 0.0, 1.0)
    return np.where(y <= 0.04045, y / 12.92, np.power((y + 0.055) / 1.055, 2.4))


def aces_filmic(linear: ArrayLike) -> NDArray[np.float64]:
    """Narkowicz's fit of the ACES reference tone curve (2015), ``x (2.51 x + 0.03) / (x (2.43 x + 0.59) +
    0.14)`` for ``x >= 0``, clipped to [0, 1]: display-linear values that roll highlights off smoothly
    (``x = 1`` gives 0.80; the curve reaches 1 at ``x`` of about 7.24)."""
    x = np.maximum(np.asarray(linear, dtype=np.float64), 0.0)
    return np.clip(x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0)


def filmic_encode(linear: ArrayLike) -> NDArray[np.float64]:
    """``srgb_encode(aces_filmic(linear))``: the preview's "filmic" display curve."""
    return srgb_encode(aces_filmic(linear))


def to_display_8bit(image: ArrayLike, *, exposure_ev: float = 0.0) -> NDArray[np.uint8]:
    """Linear radiance ``(H, W, 3)`` scaled by ``2**exposure_ev``, sRGB-encoded, rounded to 8 bits."""
    img = np.asarray(image, dtype=np.float64)
    if not np.isfinite(exposure_ev):
        raise InputError(f"exposure must be a finite number of EV, got {exposure_ev!r}")
    if not np.all(np.isfinite(img)):
        raise InputError("image: radiance must be finite to be displayed")
    return np.asarray(np.round(srgb_encode(img * 2.0**exposure_ev) * 255.0), dtype=np.uint8)


#: Percent of a frame's lit pixels that ``auto_exposure_ev`` keeps within the display's white.
AUTO_EXPOSURE_PERCENTILE = 99.0


def auto_exposure_ev(image: ArrayLike, percentile: float = AUTO_EXPOSURE_PERCENTILE) -> float:
    """The exposure (EV) at which ``percentile`` % of the lit pixels of ``image`` (linear, ``(H, W, 3)``)
    stay within the display's white in every channel: ``-log2`` of that percentile of each pixel's
    brightest channel, over the pixels with any light (a black backdrop does not count). 0 for an image with
    no light. The curves clip at 1 (linear, sRGB) or roll off towards it (filmic), so the brightest 1 % are
    left to clip: a sun's glint or a lamp seen directly should not set the exposure of the whole frame."""
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 3 or img.shape[2] != 3:
        raise InputError(f"image: expected (H, W, 3) linear radiance, got shape {img.shape}")
    if not 0.0 < percentile <= 100.0:
        raise InputError(f"auto exposure: the percentile must be in (0, 100], got {percentile!r}")
    brightest = img.max(axis=2)
    lit = brightest[np.isfinite(brightest) & (brightest > 0.0)]
    if lit.size == 0:
        return 0.0
    return float(-np.log2(np.percentile(lit, percentile)))
