"""Preview schemes side by side on one small field: Haar selection rules and truncated PCA.

``compare_previews`` builds each scheme from the field, relights it under every named lighting sequence
and compares with the exact relight (``sum_n F[p, n] * lighting[n]``), frame by frame
(``preview_quality``). docs/preview.md reports its figures for the virtual stage's glossy and mirror balls.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .haar import haar2
from .preview_compress import compress_transport
from .preview_pca import pca_transport, relight_pca
from .preview_quality import flicker, quality
from .preview_transport import PreviewTransport, lighting_image, relight_transport

FloatArray = NDArray[np.float64]

#: ``(selection, coarse, dtype)`` of the Haar schemes compared by default.
HAAR_SCHEMES: tuple[tuple[str, int, str] | tuple[str, int, str, bool], ...] = (
    ("global", 0, "float32", True),
    ("global", 0, "float32"),
    ("global", 0, "float16"),
    ("count", 0, "float32"),
    ("relative", 0, "float32"),
    ("global", 4, "float32"),
    ("global", 8, "float32"),
)


def compare_previews(
    field: ArrayLike,
    texels: ArrayLike,
    size: int,
    lightings: Mapping[str, ArrayLike],
    *,
    budget: int,
    haar: Sequence[tuple[str, int, str] | tuple[str, int, str, bool]] = HAAR_SCHEMES,
    ranks: Sequence[int] | None = None,
    lighting_terms: Sequence[int] = (),
) -> list[dict[str, Any]]:
    """Figures of each scheme under each lighting, one dict per (scheme, lighting).

    Parameters
    ----------
    field : array_like, shape (R, C, N, 3)
        A small reflectance field, 1/sr (held in memory).
    texels : array_like of int, shape (N, 2)
        Fisheye ``(row, col)`` of each texel; ``size`` the Haar domain's side.
    lightings : mapping of name to array_like, shape (F, N, 3)
        Radiance times solid angle per texel, ``F`` frames of a motion (``F >= 2`` gives ``flicker``).
    budget : int
        Average Haar terms per pixel.
    haar : sequence of (selection, coarse, dtype) or (selection, coarse, dtype, across_pixels)
        The Haar schemes (``preview_compress``; ``across_pixels`` False unless given, named "haar4d"
        when True); a coarse block larger than the budget is skipped.
    ranks : sequence of int, optional
        PCA ranks; default ``budget`` (the same per-pixel cost) and ``4/3 budget`` (the same per-pixel
        storage).
    lighting_terms : sequence of int
        Ng, Ramamoorthi & Hanrahan's order, for comparison: every transport coefficient kept and the
        lighting truncated each frame to its ``K`` largest Haar terms (chosen afresh every frame).

    Returns
    -------
    list of dict
        ``scheme``, ``terms_per_pixel`` (mean; PCA: the rank), ``max_terms_per_pixel``, ``bytes``,
        ``lighting``, the worst frame's ``relative_l2`` and ``p95_relative``, the range of
        ``peak_ratio`` and ``energy_ratio`` over frames, ``flicker`` and, to compare it with, the exact
        sequence's own frame-to-frame change ``exact_motion`` (both None for one frame; both mean
        something only when the frames are one motion in small steps).
    """
    data = np.asarray(field)
    if data.ndim != 4 or data.shape[3] != 3:
        raise InputError(f"field: expected shape (R, C, N, 3), got {data.shape}")
    rows, cols, n, _ = data.shape
    frames = {name: _frames(name, value, n) for name, value in lightings.items()}
    wide = data.astype(np.float64).reshape(rows * cols, n, 3)
    exact = {
        name: np.einsum("pnc,fnc->fpc", wide, light).reshape(-1, rows, cols, 3)
        for name, light in frames.items()
    }
    out: list[dict[str, Any]] = []
    for selection, coarse, dtype, *across in haar:
        if coarse * coarse > budget:
            continue
        pixels = bool(across and across[0])
        transport = compress_transport(
            data,
            texels,
            size,
            budget=budget,
            selection=selection,
            coarse=coarse,
            dtype=dtype,
            across_pixels=pixels,
        )
        counts = np.diff(transport.offsets)
        name = ("haar4d " if pixels else "haar ") + selection
        name += f" + coarse {coarse}x{coarse}" if coarse else ""
        scheme = {
            "scheme": name + ("" if dtype == "float32" else f" {dtype}"),
            "terms_per_pixel": float(counts.mean()),
            "max_terms_per_pixel": int(counts.max()),
            "bytes": transport.nbytes,
        }
        out += _rows(scheme, frames, exact, functools.partial(_relight_haar, transport, texels))
    for rank in ranks if ranks is not None else (budget, round(budget * 4 / 3)):
        pca = pca_transport(data, min(rank, rows * cols * 3, n))
        scheme = {
            "scheme": f"pca rank {pca.rank}",
            "terms_per_pixel": float(pca.rank),
            "max_terms_per_pixel": pca.rank,
            "bytes": pca.nbytes,
        }
        out += _rows(scheme, frames, exact, functools.partial(relight_pca, pca))
    if lighting_terms:
        full = compress_transport(data, texels, size, budget=None, across_pixels=False)
        for count in lighting_terms:
            scheme = {
                "scheme": f"haar lighting top {count}",
                "terms_per_pixel": float(count),
                "max_terms_per_pixel": count,
                "bytes": full.nbytes,
            }
            relight = functools.partial(_relight_lighting_top, full, texels, count)
            out += _rows(scheme, frames, exact, relight)
    return out


def _relight_haar(transport: PreviewTransport, texels: ArrayLike, lighting: FloatArray) -> FloatArray:
    return relight_transport(transport, lighting, texels)


def _relight_lighting_top(
    transport: PreviewTransport, texels: ArrayLike, count: int, lighting: FloatArray
) -> FloatArray:
    """The relight with only the ``count`` largest Haar terms of the lighting (|l|^2 over RGB)."""
    coefficients = haar2(lighting_image(lighting, texels, transport.size), axes=(0, 1)).reshape(-1, 3)
    magnitude = (coefficients**2).sum(axis=1)
    kept = np.zeros_like(coefficients)
    top = np.argsort(-magnitude, kind="stable")[:count]
    kept[top] = coefficients[top]
    pixels = transport.rows * transport.cols
    pixel = np.repeat(np.arange(pixels), np.diff(transport.offsets))
    index = transport.index.astype(np.int64)
    out = np.empty((pixels, 3))
    for c in range(3):
        terms = transport.values[:, c].astype(np.float64) * kept[index, c]
        out[:, c] = np.bincount(pixel, weights=terms, minlength=pixels)
    return out.reshape(transport.rows, transport.cols, 3)


def _frames(name: str, value: ArrayLike, n: int) -> FloatArray:
    light = np.asarray(value, dtype=np.float64)
    if light.ndim != 3 or light.shape[1:] != (n, 3) or light.shape[0] < 1:
        raise InputError(f"lighting {name!r}: expected shape (F, {n}, 3), got {light.shape}")
    return light


def _rows(
    scheme: dict[str, Any],
    frames: Mapping[str, FloatArray],
    exact: Mapping[str, FloatArray],
    relight: Callable[[FloatArray], FloatArray],
) -> list[dict[str, Any]]:
    rows = []
    for name, light in frames.items():
        approx = np.stack([relight(frame) for frame in light])
        figures = [quality(a, b) for a, b in zip(approx, exact[name], strict=True)]
        peak = [f["peak_ratio"] for f in figures]
        energy = [f["energy_ratio"] for f in figures]
        rows.append(
            {
                **scheme,
                "lighting": name,
                "relative_l2": max(f["relative_l2"] for f in figures),
                "p95_relative": max(f["p95_relative"] for f in figures),
                "peak_ratio": (min(peak), max(peak)),
                "energy_ratio": (min(energy), max(energy)),
                "flicker": flicker(approx, exact[name]) if len(light) > 1 else None,
                "exact_motion": flicker(np.zeros_like(approx), exact[name]) if len(light) > 1 else None,
            }
        )
    return rows
