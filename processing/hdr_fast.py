"""``merge_linear`` (and ``subtract_dark`` before it) compiled with numba: the same arithmetic, fused.

The reference (:mod:`.hdr`) makes a dozen frame-sized float64 temporaries per exposure and pass; this
kernel reads each raw sample once into a tile of ``TILE`` elements that stays in the CPU's cache, runs the
read-noise start and every re-weighting pass on it, and writes only the radiance (float32) and the clip
flag. Every operation is the reference's, in its order and precision (float32 for the dark correction,
float64 for the merge; no fast-math, so no reassociation or fused multiply-add), so the results are the
reference's bit for bit (tested). Only the elements asked for are merged: a fisheye frame's pixels outside
the image circle are skipped.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .hdr import QUANTISATION_VARIANCE

#: Elements merged together: E exposures of float64 samples and weights, a few tens of KiB.
TILE = 512


def merge_linear_elements(
    raw: NDArray[Any],
    index: NDArray[np.int64],
    exposure_times: NDArray[np.float64],
    dark: NDArray[np.float32] | None,
    *,
    black_level: float,
    saturation: float,
    gain: float,
    read_noise: float,
    iterations: int = 4,
    headroom_sigma: float = 4.0,
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """``hdr.merge_linear(hdr.subtract_dark(...))``'s radiance and clip flags at some elements of a bracket.

    Parameters
    ----------
    raw : ndarray, shape (E, M0), uint8 or uint16
        Raw values in DN, each exposure's frame flattened (C order).
    index : ndarray of int64, shape (M,)
        The elements (flat positions in a frame) to merge.
    exposure_times : ndarray, shape (E,)
        Seconds.
    dark : ndarray of float32, shape (E, M0), or None
        Mean dark frame of each exposure, DN, flattened like ``raw``; None: the uniform black level.
    black_level, saturation, gain, read_noise, iterations, headroom_sigma
        As for ``hdr.merge_linear`` (``gain``: electrons per DN).

    Returns
    -------
    radiance : ndarray of float32, shape (M,)
        DN/s; a sample clipped in every exposure reads ``(saturation - black_level) / t_min``.
    clipped : ndarray of bool, shape (M,)
    """
    times = np.ascontiguousarray(exposure_times, dtype=np.float64)
    use_dark = dark is not None
    offsets = dark if dark is not None else np.zeros((1, 1), np.float32)
    radiance = np.empty(index.shape[0], np.float32)
    clipped = np.empty(index.shape[0], np.bool_)
    _merge(
        raw,
        np.ascontiguousarray(index, dtype=np.int64),
        times,
        offsets,
        use_dark,
        float(black_level),
        float(saturation),
        float(gain),
        float(read_noise * read_noise + QUANTISATION_VARIANCE),
        int(iterations),
        float(headroom_sigma),
        radiance,
        clipped,
    )
    return radiance, clipped


@njit(nogil=True, cache=True, error_model="numpy")
def _merge(  # noqa: PLR0917 - one fused kernel, the reference's steps in order
    raw: Any,
    index: Any,
    times: Any,
    dark: Any,
    use_dark: bool,
    black: float,
    saturation: float,
    gain: float,
    s2: float,
    iterations: int,
    headroom: float,
    radiance: Any,
    clipped: Any,
) -> None:
    n_exp = raw.shape[0]
    total = index.shape[0]
    full = saturation - black
    t_min = times.min()
    sat32 = np.float32(saturation)
    black32 = np.float32(black)
    below = np.nextafter(sat32, np.float32(0.0))
    y = np.empty((n_exp, TILE))
    unclipped = np.empty((n_exp, TILE), np.bool_)
    x = np.empty(TILE)
    num = np.empty(TILE)
    den = np.empty(TILE)
    num_any = np.empty(TILE)
    den_any = np.empty(TILE)
    for start in range(0, total, TILE):
        m = min(TILE, total - start)
        for k in range(n_exp):
            t = times[k]
            for i in range(m):
                q = index[start + i]
                d = raw[k, q]
                if use_dark:  # hdr.subtract_dark, in float32
                    v = np.float32(np.float32(d) - dark[k, q]) + black32
                    v = min(v, below)
                    if d >= saturation:
                        v = sat32
                    unclipped[k, i] = v < sat32
                    y[k, i] = (np.float64(v) - black) / t
                else:
                    unclipped[k, i] = d < saturation
                    y[k, i] = (np.float64(d) - black) / t
        for i in range(m):  # the read-noise-only start
            num[i] = 0.0
            den[i] = 0.0
        for k in range(n_exp):
            tt = times[k] * times[k]
            for i in range(m):
                w = tt if unclipped[k, i] else 0.0
                num[i] += w * y[k, i]
                den[i] += w
        for i in range(m):
            clipped[start + i] = den[i] == 0
            x[i] = 0.0 if den[i] == 0 else num[i] / den[i]
        for _ in range(iterations):
            for i in range(m):
                num[i] = 0.0
                den[i] = 0.0
                num_any[i] = 0.0
                den_any[i] = 0.0
            for k in range(n_exp):
                t = times[k]
                tt = t * t
                for i in range(m):
                    xp = max(x[i], 0.0)
                    mean_dn = xp * t
                    var_dn = mean_dn / gain + s2
                    w_any = tt / var_dn if unclipped[k, i] else 0.0
                    w = w_any if mean_dn + headroom * math.sqrt(var_dn) < full else 0.0
                    num[i] += w * y[k, i]
                    den[i] += w
                    num_any[i] += w_any * y[k, i]
                    den_any[i] += w_any
            for i in range(m):
                if den[i] == 0:
                    num[i] = num_any[i]
                    den[i] = den_any[i]
                if den[i] > 0:
                    x[i] = num[i] / den[i]
        for i in range(m):
            radiance[start + i] = np.float32(full / t_min) if clipped[start + i] else np.float32(x[i])
