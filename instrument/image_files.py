"""Relit images to files, for the command line, the relighting window and the turntable alike.

EXR holds linear radiance (float, never negative); PNG holds the display image, 8-bit sRGB through
``processing.tonemap.to_display_8bit``. Images are (R, C, 3), row 0 at the top.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from dualstage.processing import tonemap
from dualstage.processing.envmap import write_envmap
from dualstage.processing.envmap.io import check_alpha
from dualstage.processing.errors import InputError


def write_png(path: Path, rgb: NDArray[np.uint8], alpha: NDArray[np.uint8] | None = None) -> None:
    """Write an 8-bit RGB image (R, C, 3), with ``alpha`` (R, C) as RGBA; ``InputError`` naming ``path``
    when it cannot be written."""
    bgr = rgb[..., ::-1]  # OpenCV writes BGR(A)
    pixels = bgr if alpha is None else np.concatenate([bgr, alpha[..., None]], axis=2)
    if not cv2.imwrite(str(path), np.ascontiguousarray(pixels)):
        raise InputError(f"{path}: could not write the PNG")


def write_image(
    path: Path,
    image: NDArray[np.float64],
    *,
    exposure_ev: float = 0.0,
    alpha: NDArray[np.floating] | None = None,
) -> str:
    """Write the relit ``image`` (R, C, 3), scaled by ``2 ** exposure_ev``, as EXR or PNG by the suffix;
    returns a note for the user (empty, or what was changed).

    EXR holds radiance, which is never negative: a noisy field relit in the dark can dip below zero by its
    noise, and those samples are written as 0 (the note says how many).

    ``alpha`` (R, C), 0..1: the matte, written as EXR's A channel with the colour as given (OpenEXR's
    colour is premultiplied: give the object over black, ``render --background none``, for a compositor),
    or as a PNG's alpha with the colour divided by it first (PNG's alpha is straight, not premultiplied).
    """
    negative = int(np.count_nonzero(image < 0))
    matte = None if alpha is None else check_alpha(alpha, image.shape[:2], source=f"{path}")
    if path.suffix.lower() == ".exr":
        write_envmap(path, np.maximum(image * 2.0**exposure_ev, 0.0), alpha=matte)
        return f"; {negative} negative samples (noise) written as 0" if negative else ""
    colour = np.maximum(image, 0.0)
    if matte is None:
        write_png(path, tonemap.to_display_8bit(colour, exposure_ev=exposure_ev))
        return ""
    # Straight alpha: where the object covers a share of the pixel, its colour is the premultiplied
    # value over that share; where nothing covers it, nothing is shown (transparent, colour irrelevant).
    straight = np.where(matte[..., None] > 1e-6, colour / np.maximum(matte, 1e-6)[..., None], 0.0)
    coded = np.round(np.clip(matte, 0.0, 1.0) * 255.0).astype(np.uint8)
    write_png(path, tonemap.to_display_8bit(straight, exposure_ev=exposure_ev), coded)
    return ""
