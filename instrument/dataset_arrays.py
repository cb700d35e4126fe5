"""The arrays of a dataset (docs/dataset.md's table): how each is laid out, and checking values for them."""

from __future__ import annotations

import math
import os
from typing import Any

import numcodecs.blosc
import numpy as np
import zarr
from numpy.typing import NDArray
from zarr.abc.codec import BytesBytesCodec
from zarr.codecs import BloscCodec, Crc32cCodec
from zarr.core.array_spec import ArrayConfigParams

from dualstage.processing.errors import InputError

from .dataset_layout import Layout

#: Per-frame telemetry: name -> (dtype, trailing shape, fill value: what a frame never written reads as).
TELEMETRY: dict[str, tuple[str, tuple[int, ...], float | int]] = {
    "command": ("int32", (2,), 0),
    "readback": ("int32", (2,), 0),
    "timestamp": ("float64", (), math.nan),
    "exposure": ("float32", (), math.nan),
    "saturated": ("float32", (), math.nan),
    "l_avg": ("float32", (3,), math.nan),
    "frame_index": ("int64", (), -1),
    "attempts": ("int16", (), 0),
    "session": ("int16", (), -1),
}

#: Raw frames are written once per scan pixel at the camera's rate: speed matters more than ratio.
#: Blosc's own block size for level 1 is tens of KiB; 256 KiB blocks compress noisy frames 2.4 times
#: (8-bit) or 1.2 times (16-bit) faster at the same ratio, and decompress faster too.
RAW_CODEC = BloscCodec(cname="lz4", clevel=1, shuffle="shuffle", blocksize=256 * 1024)
#: 12/16-bit frames: bit-shuffled, so that a 12-bit sample's four zero bits compress away (1.97 : 1 against
#: 1.7 : 1 byte-shuffled at the same speed; decompressing is about a fifth slower, measured: processing
#: reads each chunk once, in 8 % of its time).
FRAMES_16_CODEC = BloscCodec(cname="lz4", clevel=1, shuffle="bitshuffle", blocksize=256 * 1024)

# A block of frames is one chunk, which Zarr hands to Blosc whole, and Zarr turns Blosc's own threads off
# at import (it compresses many small chunks at once instead): a 57 MB chunk of 12-bit frames then
# compresses on one core. Blosc's threads on (its calls made one at a time through numcodecs' lock):
# 12-bit blocks to a RAM disk at 870-1010 frames/s against 600-650; processing's reads and rate unchanged
# (measured side by side; docs/dataset.md).
numcodecs.blosc.use_threads = True
numcodecs.blosc.set_nthreads(max(1, min(4, os.cpu_count() or 1)))


#: The checksum every chunk of a dataset ends with (4 bytes): Zarr v3's own ``crc32c`` codec, so it is written
#: with the chunk in one file (a chunk and its checksum cannot disagree by a crash between two writes, as a
#: manifest beside the arrays could) and zarr checks it on every read: a truncated, emptied or bit-flipped
#: chunk is a ``ValueError``, never garbage handed to the decompressor (which can crash the process on a
#: truncated blosc stream). ``dataset_verify`` checks the same checksum without decompressing.
CHECKSUM = Crc32cCodec()


def checksummed(*codecs: BytesBytesCodec | None) -> list[BytesBytesCodec]:
    """``codecs`` (the compressors; None for none) followed by ``CHECKSUM``: every array's compressors."""
    return [*(codec for codec in codecs if codec is not None), CHECKSUM]


def frame_codecs(dtype: str) -> list[BytesBytesCodec]:
    """The codecs of raw frames: no compression for 8-bit cameras, whose noisy frames lz4 shrinks by only
    7 % (measured) for a quarter of the write time (``dualstage bench ingest``); bit-shuffled lz4 for
    12/16-bit data (ratio 1.97 for 12-bit); the checksum after either."""
    return checksummed(None if dtype == "uint8" else FRAMES_16_CODEC)


#: Every chunk is written even when it equals the fill value, so a block's chunk files always exist.
#: A runtime setting, not stored: every array is opened with it.
WRITE_ALL: ArrayConfigParams = {"write_empty_chunks": True}


def create_arrays(
    group: zarr.Group, layout: Layout, origin: NDArray[np.float64], direction: NDArray[np.float64]
) -> None:
    """Create ``raw/``, ``telemetry/`` and ``rays/`` in ``group`` and write the rays."""
    e, r, c = layout.exposures, layout.rows, layout.cols
    frame, (br, bc) = layout.frame_shape, layout.block
    group.create_array(
        "raw/frames",
        shape=(e, r, c, *frame),
        chunks=(1, br, bc, *frame),
        dtype=layout.dtype,
        fill_value=0,
        compressors=frame_codecs(layout.dtype),
        config=WRITE_ALL,
    )
    if layout.dark_frames:
        group.create_array(
            "raw/dark",
            shape=(e, layout.dark_frames, *frame),
            chunks=(1, 1, *frame),
            dtype=layout.dtype,
            fill_value=0,
            compressors=frame_codecs(layout.dtype),
            config=WRITE_ALL,
        )
    for name, (dtype, tail, fill) in TELEMETRY.items():
        group.create_array(
            f"telemetry/{name}",
            shape=(e, r, c, *tail),
            chunks=(1, br, bc, *tail),
            dtype=dtype,
            fill_value=fill,
            compressors=checksummed(RAW_CODEC),
            config=WRITE_ALL,
        )
    for name, values in (("origin", origin), ("direction", direction)):
        rays = group.create_array(
            f"rays/{name}",
            shape=values.shape,
            chunks=values.shape,
            dtype="float64",
            compressors=checksummed(),
            config=WRITE_ALL,
        )
        rays[...] = values


def check_rays(
    rays: tuple[NDArray[Any], NDArray[Any]], layout: Layout
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    if not isinstance(layout, Layout):
        raise TypeError(f"layout: expected a Layout, got {type(layout).__name__}")
    try:
        origin, direction = (np.asarray(a, dtype=np.float64) for a in rays)
    except (TypeError, ValueError):
        raise InputError("rays: expected (origin, direction), two arrays of shape (rows, cols, 3)") from None
    expected = (layout.rows, layout.cols, 3)
    for name, values in (("origin", origin), ("direction", direction)):
        if values.shape != expected:
            raise InputError(f"rays.{name}: expected shape {expected}, got {values.shape}")
        if not np.isfinite(values).all():
            raise InputError(f"rays.{name}: not all finite")
    if not np.allclose(np.linalg.norm(direction, axis=-1), 1.0, atol=1e-6):
        raise InputError("rays.direction: not unit vectors")
    return origin, direction


def check_frames(name: str, frames: object, shape: tuple[int, ...], dtype: str) -> NDArray[Any]:
    if not isinstance(frames, np.ndarray):
        raise ValueError(f"{name}: expected a numpy array, got {type(frames).__name__}")
    if frames.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {frames.shape}")
    if frames.dtype != np.dtype(dtype):
        raise ValueError(f"{name}: expected dtype {dtype} (the dataset's), got {frames.dtype}")
    return frames


def check_telemetry(name: str, values: object, shape: tuple[int, ...], dtype: str) -> NDArray[Any]:
    array = np.asarray(values)
    if array.shape != shape:
        raise ValueError(f"telemetry[{name!r}]: expected shape {shape}, got {array.shape}")
    target = np.dtype(dtype)
    if target.kind == "i":
        if array.dtype.kind not in "iu":
            raise ValueError(f"telemetry[{name!r}]: expected integers ({dtype}), got {array.dtype}")
        info = np.iinfo(target)
        if array.size and (array.min() < info.min or array.max() > info.max):
            raise ValueError(f"telemetry[{name!r}]: values outside the range of {dtype}")
    elif array.dtype.kind not in "iuf":
        raise ValueError(f"telemetry[{name!r}]: expected numbers ({dtype}), got {array.dtype}")
    return array.astype(target, copy=False)
