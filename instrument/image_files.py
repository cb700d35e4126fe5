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
from dualstage.processing.errors import InputError


def write_png(path: Path, rgb: NDArray[np.uint8]) -> None:
    """Write an 8-bit RGB image (R, C, 3); ``InputError`` naming ``path`` when it cannot be written."""
    if not cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1])):  # OpenCV writes BGR
        raise InputError(f"{path}: could not write the PNG")


def write_image(path: Path, image: NDArray[np.float64], *, exposure_ev: float = 0.0) -> str:
    """Write the relit ``image`` (R, C, 3), scaled by ``2 ** exposure_ev``, as EXR or PNG by the suffix;
    returns a note for the user (empty, or what was changed).

    EXR holds radiance, which is never negative: a noisy field relit in the dark can dip below zero by its
    noise, and those samples are written as 0 (the note says how many).
    """
    negative = int(np.count_nonzero(image < 0))
    if path.suffix.lower() == ".exr":
        write_envmap(path, np.maximum(image * 2.0**exposure_ev, 0.0))
        return f"; {negative} negative samples (noise) written as 0" if negative else ""
    write_png(path, tonemap.to_display_8bit(np.maximum(image, 0.0), exposure_ev=exposure_ev))
    return ""
