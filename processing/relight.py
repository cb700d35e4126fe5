"""Exact relighting: the dot product of every reflectance function with an environment, streamed over a field.

A reflectance field ``F`` holds, for each of ``P`` virtual pixels, its reflectance function sampled at ``N``
fisheye texels, per steradian and per colour channel (``docs/conventions.md``, "Units"). Under an environment
of radiance ``L`` (resampled into the fisheye domain) the relit pixel is

    relit[e, p, c] = sum_n F[p, n, c] L[e, n, c] dOmega[n]

in the environment's radiance units. The field may be far larger than memory (a ``np.memmap``, a Zarr array,
a Dask array): it is read in blocks of whole virtual pixels, each block once for all environments.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError

FloatArray = NDArray[np.float64]

#: Default bound on the float64 working copy of one block of the field, bytes.
DEFAULT_CHUNK_BYTES = 64 * 2**20


class FieldLike(Protocol):
    """Anything with a 3-D ``shape`` that yields array-likes when sliced along its first axis."""

    @property
    def shape(self) -> tuple[int, ...]: ...

    def __getitem__(self, key: Any, /) -> Any: ...


def lighting_vector(
    environment: ArrayLike,
    solid_angle: ArrayLike,
    *,
    texels: ArrayLike | None = None,
) -> FloatArray:
    """Texel lighting ``L dOmega`` of environments already resampled into the fisheye image.

    Parameters
    ----------
    environment : array_like, shape (H, W, C) or (E, H, W, C)
        Radiance arriving from each fisheye pixel's direction, one or ``E`` environments; finite and
        non-negative on the selected texels.
    solid_angle : array_like, shape (H, W)
        Steradians per pixel (``fisheye.solid_angle_map``).
    texels : array_like of bool, shape (H, W), optional
        The texels the field stores, in row-major order (e.g. ``fisheye.valid_mask``); default all ``H * W``.

    Returns
    -------
    ndarray of float64, shape (N, C) or (E, N, C)
        Radiance times steradians per texel: ``relit = sum_n F[p, n] * lighting[n]``.
    """
    env = np.asarray(environment, dtype=np.float64)
    if env.ndim not in (3, 4):
        raise InputError(f"environment: expected shape (H, W, C) or (E, H, W, C), got {env.shape}")
    omega = np.asarray(solid_angle, dtype=np.float64)
    if omega.shape != env.shape[-3:-1]:
        raise InputError(
            f"solid_angle: expected shape {env.shape[-3:-1]} (the environment's), got {omega.shape}"
        )
    select = np.ones(omega.shape, bool) if texels is None else np.asarray(texels)
    if select.shape != omega.shape or select.dtype != np.bool_:
        raise InputError(
            f"texels: expected a boolean mask of shape {omega.shape}, got {select.dtype} {select.shape}"
        )
    picked = env[..., select, :]  # (N, C) or (E, N, C), row-major like the field's flattening
    return _check_environment(picked) * _check_solid_angle(omega[select])[:, None]


def relight(
    field: FieldLike | ArrayLike,
    solid_angle: ArrayLike,
    environment: ArrayLike,
    *,
    max_chunk_bytes: int = DEFAULT_CHUNK_BYTES,
    progress: Callable[[int, int], None] | None = None,
) -> FloatArray:
    """Relight a reflectance field under one or many environments in one pass over the field.

    Parameters
    ----------
    field : array-like, shape (P, N, C)
        Reflectance functions per steradian (1/sr): numpy array, ``np.memmap``, Zarr or Dask array, or
        anything sliceable along ``P``; read block by block, never modified.
    solid_angle : array_like, shape (N,)
        Steradians of each texel.
    environment : array_like, shape (N, C) or (E, N, C)
        Radiance arriving through each texel; finite and non-negative.
    max_chunk_bytes : int
        Bound on the float64 working copy of one block of virtual pixels (at least one pixel per block).
        The block as read from ``field`` adds its own size in the field's dtype.
    progress : callable, optional
        Called as ``progress(done, total)`` in virtual pixels after each block.

    Returns
    -------
    ndarray of float64, shape (P, C) or (E, P, C)
        Relit pixels in the environment's radiance units.
    """
    omega = _check_solid_angle(np.asarray(solid_angle, dtype=np.float64))
    env = np.asarray(environment, dtype=np.float64)
    if env.ndim not in (2, 3):
        raise InputError(f"environment: expected shape (N, C) or (E, N, C), got {env.shape}")
    if env.shape[-2] != omega.shape[0]:
        raise InputError(
            f"environment: has {env.shape[-2]} texels, solid_angle has {omega.shape[0]}; both must be N"
        )
    lighting = _check_environment(env) * omega[:, None]
    return relight_with_lighting(field, lighting, max_chunk_bytes=max_chunk_bytes, progress=progress)


def relight_with_lighting(
    field: FieldLike | ArrayLike,
    lighting: ArrayLike,
    *,
    max_chunk_bytes: int = DEFAULT_CHUNK_BYTES,
    progress: Callable[[int, int], None] | None = None,
) -> FloatArray:
    """``relight`` with the texel lighting ``L dOmega`` given directly (``lighting_vector``'s output).

    Parameters
    ----------
    field : array-like, shape (P, N, C)
        As for ``relight``.
    lighting : array_like, shape (N, C) or (E, N, C)
        Radiance times steradians per texel (any sign: a difference of lights is allowed here).
    max_chunk_bytes, progress
        As for ``relight``.

    Returns
    -------
    ndarray of float64, shape (P, C) or (E, P, C)
    """
    light = np.asarray(lighting, dtype=np.float64)
    single = light.ndim == 2
    if light.ndim not in (2, 3):
        raise InputError(f"lighting: expected shape (N, C) or (E, N, C), got {light.shape}")
    if not np.all(np.isfinite(light)):
        raise InputError("lighting: contains NaN or infinite values")
    light3 = light[None] if single else light
    # A nested list or other plain array-like becomes an array; array types keep their own slicing.
    source: Any = field if hasattr(field, "shape") else np.asarray(field)
    shape = _field_shape(source)
    pixels, texels, channels = shape
    if (texels, channels) != light3.shape[1:]:
        raise InputError(
            f"field: texels and channels {(texels, channels)} do not match the lighting's {light3.shape[1:]}"
        )
    if isinstance(max_chunk_bytes, bool) or not isinstance(max_chunk_bytes, int) or max_chunk_bytes <= 0:
        raise InputError(f"max_chunk_bytes: must be a positive integer, got {max_chunk_bytes!r}")

    rows = _rows_per_block(source, texels * channels * 8, max_chunk_bytes)
    # Per channel, (E, N) lighting as an (N, E) contiguous matrix for the block's (rows, N) @ (N, E).
    light_t = np.ascontiguousarray(light3.transpose(2, 1, 0))  # (C, N, E)
    out = np.empty((light3.shape[0], pixels, channels))
    for start in range(0, pixels, rows):
        stop = min(start + rows, pixels)
        block = np.asarray(source[start:stop])
        if block.shape != (stop - start, texels, channels):
            raise InputError(
                f"field: rows {start}:{stop} have shape {block.shape}, not {(stop - start, texels, channels)}"
            )
        # One float64 copy, channel-major, so each channel is a contiguous (rows, N) matrix for BLAS.
        work = np.empty((channels, stop - start, texels))
        work[...] = block.transpose(2, 0, 1)
        del block
        if not np.all(np.isfinite(work)):
            raise InputError(f"field: virtual pixels {start}:{stop} hold NaN or infinite values")
        for c in range(channels):
            out[:, start:stop, c] = (work[c] @ light_t[c]).T
        del work
        if progress is not None:
            progress(stop, pixels)
    return out[0] if single else out


def _rows_per_block(field: object, bytes_per_row: int, max_chunk_bytes: int) -> int:
    """Virtual pixels per block: as many as fit, rounded down to whole storage chunks where possible."""
    rows = max(1, max_chunk_bytes // bytes_per_row)
    chunks = getattr(field, "chunks", None)  # zarr: tuple of ints; dask: tuple of tuples
    if isinstance(chunks, tuple) and chunks:
        first = chunks[0]
        step = first[0] if isinstance(first, tuple) and first else first
        if isinstance(step, int | np.integer) and 0 < step <= rows:
            rows = (rows // int(step)) * int(step)  # whole chunks: each is decompressed once
    return int(rows)


def _field_shape(field: object) -> tuple[int, int, int]:
    shape = getattr(field, "shape", None)
    if shape is None or not hasattr(field, "__getitem__"):
        raise InputError(f"field: expected an array of shape (P, N, C), got {type(field).__name__}")
    dims = tuple(int(s) for s in shape)
    if len(dims) != 3:
        raise InputError(f"field: expected shape (P, N, C), got {dims}")
    dtype = getattr(field, "dtype", None)
    if dtype is not None and not (np.issubdtype(dtype, np.floating) or np.issubdtype(dtype, np.integer)):
        raise InputError(f"field: expected real numbers, got dtype {dtype}")
    return dims[0], dims[1], dims[2]


def _check_solid_angle(omega: FloatArray) -> FloatArray:
    if omega.ndim != 1:
        raise InputError(f"solid_angle: expected one value per texel, shape (N,), got {omega.shape}")
    if not np.all(np.isfinite(omega)) or np.any(omega < 0):
        raise InputError("solid_angle: must be finite, non-negative steradians")
    if omega.sum() > 4 * math.pi * 1.01:
        raise InputError(f"solid_angle: sums to {omega.sum():.3f} sr, more than the whole sphere (4 pi)")
    return omega


def _check_environment(env: FloatArray) -> FloatArray:
    if not np.all(np.isfinite(env)):
        raise InputError("environment: contains NaN or infinite radiance")
    if np.any(env < 0):
        raise InputError("environment: contains negative radiance")
    return env
