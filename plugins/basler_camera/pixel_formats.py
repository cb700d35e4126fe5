"""The pixel formats the Basler driver takes, their true bit depths, and their frames as RGB.

A dataset's frames are RGB, shape (H, W, 3) (``instrument.dataset_layout``): a mono frame is the same
samples in all three channels, a BGR frame is reordered, and a raw Bayer frame is demosaiced with OpenCV's
bilinear ``cvtColor``. Samples keep their values: a 12-bit format gives ``uint16`` samples in 0..4095 (LSB
aligned, as pylon delivers unpacked formats), so ``2**bits - 1`` is the clip level.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray


class Layout(StrEnum):
    """How a format's samples sit in a frame."""

    MONO = "mono"  # (H, W): one sample a pixel
    RGB = "rgb"  # (H, W, 3), red first
    BGR = "bgr"  # (H, W, 3), blue first
    BAYER = "bayer"  # (H, W): one colour a pixel, in a 2 x 2 colour filter pattern


@dataclass(frozen=True)
class PixelFormat:
    """One pixel format: its GenICam name (the SFNC name: ``RGB8``, not the older ``RGB8Packed``), its
    bits per sample and layout, and for a Bayer format the OpenCV code that demosaics it."""

    name: str
    bits: int
    layout: Layout
    demosaic: int | None = None

    @property
    def saturation(self) -> int:
        """The sample value at which a pixel clips: ``2**bits - 1``."""
        return (1 << self.bits) - 1

    @property
    def dtype(self) -> type[np.unsignedinteger[Any]]:
        return np.uint8 if self.bits <= 8 else np.uint16

    @property
    def colour(self) -> bool:
        return self.layout is not Layout.MONO


def _formats() -> dict[str, PixelFormat]:
    table = [PixelFormat(f"Mono{bits}", bits, Layout.MONO) for bits in (8, 10, 12, 16)]
    table += [PixelFormat("RGB8", 8, Layout.RGB), PixelFormat("BGR8", 8, Layout.BGR)]
    # OpenCV's four-letter codes name the 2 x 2 pattern from the top-left pixel, as GenICam does.
    patterns = {"RG": "RGGB", "BG": "BGGR", "GR": "GRBG", "GB": "GBRG"}
    for pattern, letters in patterns.items():
        code = getattr(cv2, f"COLOR_Bayer{letters}2RGB")
        table += [PixelFormat(f"Bayer{pattern}{bits}", bits, Layout.BAYER, code) for bits in (8, 10, 12, 16)]
    return {f.name: f for f in table}


#: Every format the driver takes, by SFNC name.
FORMATS: dict[str, PixelFormat] = _formats()

#: Older cameras (and pylon's emulator) name the packed colour formats so.
_LEGACY = {"RGB8Packed": "RGB8", "BGR8Packed": "BGR8"}


def lookup(name: str) -> PixelFormat | None:
    """The format a camera calls ``name`` (``RGB8Packed`` is ``RGB8``), or None when the driver lacks it."""
    return FORMATS.get(_LEGACY.get(name, name))


def camera_name(wanted: PixelFormat, offered: Iterable[str]) -> str | None:
    """The camera's own name for ``wanted`` among the names it ``offered`` (its ``PixelFormat`` entries),
    or None if it offers it under neither the SFNC nor the older name."""
    for name in offered:
        if lookup(name) == wanted:
            return name
    return None


def supported(offered: Iterable[str]) -> list[str]:
    """The formats among ``offered`` that the driver takes, by their SFNC names."""
    return [found.name for name in offered if (found := lookup(name)) is not None]


def to_rgb(raw: NDArray[Any], fmt: PixelFormat) -> NDArray[Any]:
    """A frame as pylon delivers it in ``fmt`` (shape (H, W), or (H, W, 3) for RGB8/BGR8) as contiguous
    RGB, shape (H, W, 3), of ``fmt.dtype``; the sample values are unchanged (demosaicing interpolates)."""
    expected = 3 if fmt.layout in (Layout.RGB, Layout.BGR) else 2
    if raw.ndim != expected or (expected == 3 and raw.shape[2] != 3):
        raise ValueError(f"a {fmt.name} frame must have {expected} dimensions, got shape {raw.shape}")
    if raw.dtype != fmt.dtype:
        raise ValueError(f"a {fmt.name} frame holds {np.dtype(fmt.dtype).name} samples, got {raw.dtype}")
    if fmt.layout is Layout.MONO:
        return np.repeat(raw[:, :, np.newaxis], 3, axis=2)
    if fmt.layout is Layout.RGB:
        return np.ascontiguousarray(raw)
    if fmt.layout is Layout.BGR:
        return np.ascontiguousarray(raw[:, :, ::-1])
    assert fmt.demosaic is not None
    return np.ascontiguousarray(cv2.cvtColor(np.ascontiguousarray(raw), fmt.demosaic))


def saturated_fraction(raw: NDArray[Any], fmt: PixelFormat) -> float:
    """Fraction of the sensor's samples (of the frame as delivered: a Bayer frame's raw samples, before
    demosaicing spreads them) at ``fmt``'s clip level, in [0, 1]."""
    if raw.size == 0:
        return 0.0
    return float(np.count_nonzero(raw >= fmt.saturation)) / raw.size
