"""How far a preview's relit images are from the exact relight: the figures docs/preview.md reports.

Every function takes the approximation first and the exact image second, both ``(..., 3)`` (RGB last);
a pixel's magnitude is its RGB Euclidean norm, its brightness the sum of its channels.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError

FloatArray = NDArray[np.float64]


def _pair(approx: ArrayLike, exact: ArrayLike) -> tuple[FloatArray, FloatArray]:
    a = np.asarray(approx, dtype=np.float64)
    b = np.asarray(exact, dtype=np.float64)
    if a.shape != b.shape or a.ndim < 1 or a.shape[-1] != 3 or a.size == 0:
        raise InputError(f"images: expected two equal shapes (..., 3), got {a.shape} and {b.shape}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise InputError("images: must be finite")
    return a.reshape(-1, 3), b.reshape(-1, 3)


def relative_l2(approx: ArrayLike, exact: ArrayLike) -> float:
    """``|approx - exact| / |exact|`` over the whole image (inf when the exact image is black)."""
    a, b = _pair(approx, exact)
    norm = float(np.linalg.norm(b))
    error = float(np.linalg.norm(a - b))
    return error / norm if norm > 0 else (0.0 if error == 0 else math.inf)


def p95_relative(approx: ArrayLike, exact: ArrayLike, *, floor: float = 0.01) -> float:
    """The 95th percentile over pixels of ``|a_p - b_p| / max(|b_p|, floor * mean_p |b_p|)``.

    The floor keeps pixels that are black in the exact image from dividing by zero: an error of 1 %
    of the image's mean pixel counts as 1 there.
    """
    a, b = _pair(approx, exact)
    if not floor > 0:
        raise InputError(f"floor: expected a positive fraction of the mean pixel, got {floor}")
    magnitude = np.linalg.norm(b, axis=1)
    scale = np.maximum(magnitude, floor * magnitude.mean())
    error = np.linalg.norm(a - b, axis=1)
    ratio = np.divide(error, scale, out=np.where(error > 0, np.inf, 0.0), where=scale > 0)
    return float(np.percentile(ratio, 95))


def bright_ratios(approx: ArrayLike, exact: ArrayLike, *, fraction: float = 0.005) -> tuple[float, float]:
    """``(peak, energy)`` over the exact image's brightest ``fraction`` of pixels (at least one).

    ``peak`` is the approximation's brightest of those pixels over the exact one's, ``energy`` their
    summed brightness over the exact sum: how a highlight or a sun's glint keeps its strength (1 is
    exact; below 1, blurred or dimmed).
    """
    a, b = _pair(approx, exact)
    if not 0 < fraction <= 1:
        raise InputError(f"fraction: expected a fraction of the pixels in (0, 1], got {fraction}")
    sa, sb = a.sum(axis=1), b.sum(axis=1)
    count = max(1, math.ceil(fraction * sb.size))
    brightest = np.argsort(sb, kind="stable")[-count:]
    peak, energy = float(sb[brightest].max()), float(sb[brightest].sum())
    if not (peak > 0 and energy > 0):
        raise InputError("exact image: its brightest pixels are black, so there is no highlight to compare")
    return float(sa[brightest].max()) / peak, float(sa[brightest].sum()) / energy


def flicker(frames_approx: ArrayLike, frames_exact: ArrayLike) -> float:
    """Frame-to-frame change the approximation has and the exact sequence does not, relative to it.

    ``sqrt(mean_f |da_f - db_f|^2) / sqrt(mean_f |b_f|^2)`` with ``da_f = a_{f+1} - a_f``, over frames
    ``(F, ..., 3)``, ``F >= 2``, of one smooth motion (a rotation in small steps). An error that moves
    with the image gives 0; one that jumps between frames (lighting terms chosen afresh each frame, a
    highlight crossing the blocks of a truncated basis) counts in full.
    """
    a = np.asarray(frames_approx, dtype=np.float64)
    b = np.asarray(frames_exact, dtype=np.float64)
    if a.shape != b.shape or a.ndim < 2 or a.shape[0] < 2 or a.shape[-1] != 3:
        raise InputError(f"frames: expected two equal shapes (F >= 2, ..., 3), got {a.shape} and {b.shape}")
    jump = np.diff(a - b, axis=0).reshape(a.shape[0] - 1, -1)
    mean_exact = float((b.reshape(b.shape[0], -1) ** 2).sum(axis=1).mean())
    if not mean_exact > 0:
        raise InputError("exact frames: all black")
    return math.sqrt(float((jump**2).sum(axis=1).mean()) / mean_exact)


def quality(approx: ArrayLike, exact: ArrayLike) -> dict[str, float]:
    """``relative_l2``, ``p95_relative`` and both ``bright_ratios`` of one image, as a dict."""
    peak, energy = bright_ratios(approx, exact)
    return {
        "relative_l2": relative_l2(approx, exact),
        "p95_relative": p95_relative(approx, exact),
        "peak_ratio": peak,
        "energy_ratio": energy,
    }
