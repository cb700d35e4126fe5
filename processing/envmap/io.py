"""Reading and writing environment maps: OpenEXR, Radiance ``.hdr``, and 8/16-bit PNG/JPEG (sRGB).

In memory a map is a float array of shape ``(H, W, 3)``: linear RGB radiance, row 0 at the top. Files are
chosen by suffix. Every bad file raises :class:`~dualstage.processing.errors.InputError` naming the file and
what is wrong with it: missing, unreadable or truncated, wrong channel count, NaN/Inf or negative radiance.
PNG/JPEG pixels are display-encoded sRGB and are decoded with the exact sRGB transfer function; PNG
output is an 8-bit sRGB preview clipped to [0, 1] (radiance above 1 is lost), for looking at, not computing.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import OpenEXR
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..tonemap import srgb_decode as srgb_to_linear
from ..tonemap import srgb_encode as linear_to_srgb

FloatArray = NDArray[np.float64]

READ_SUFFIXES = (".exr", ".hdr", ".png", ".jpg", ".jpeg")
WRITE_SUFFIXES = (".exr", ".hdr", ".png")


def check_radiance(image: ArrayLike, *, source: str) -> NDArray[np.floating]:
    """Validate a map: shape ``(H, W, 3)``, real numbers, finite and non-negative; errors name ``source``."""
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] < 1 or a.shape[1] < 1:
        channels = a.shape[2] if a.ndim == 3 else 1
        raise InputError(
            f"{source}: an environment map needs 3 channels (RGB) and shape (H, W, 3); "
            f"got shape {a.shape} ({channels} channel(s))"
        )
    if not np.issubdtype(a.dtype, np.floating):
        raise InputError(f"{source}: radiance must be floating point, got dtype {a.dtype}")
    bad = int(np.count_nonzero(~np.all(np.isfinite(a), axis=-1)))
    if bad:
        raise InputError(f"{source}: {bad} pixel(s) hold NaN or infinite radiance")
    negative = int(np.count_nonzero(np.any(a < 0, axis=-1)))
    if negative:
        raise InputError(f"{source}: {negative} pixel(s) hold negative radiance (min {float(a.min()):.4g})")
    return a


def _suffix(path: Path, allowed: tuple[str, ...], verb: str) -> str:
    suffix = path.suffix.lower()
    if suffix not in allowed:
        raise InputError(
            f"{path}: cannot {verb} environment maps with suffix {path.suffix or '(none)'!r}; "
            f"use one of {', '.join(allowed)}"
        )
    return suffix


def read_envmap(path: str | Path) -> NDArray[np.float32]:
    """Read an environment map file; returns float32 linear RGB radiance, shape ``(H, W, 3)``.

    ``.exr`` (R, G, B channels of any pixel type), ``.hdr`` (Radiance RGBE), ``.png``/``.jpg``/``.jpeg``
    (8 or 16 bit, sRGB-decoded to linear [0, 1]; an alpha channel is ignored).
    """
    p = Path(path)
    suffix = _suffix(p, READ_SUFFIXES, "read")
    if not p.is_file():
        raise InputError(f"{p}: no such file" if not p.exists() else f"{p}: not a file")
    if suffix == ".exr":
        image = _read_exr(p)
    elif suffix == ".hdr":
        raw = _cv2_read(p, cv2.IMREAD_ANYDEPTH | cv2.IMREAD_COLOR)
        image = raw[..., ::-1].astype(np.float32)
    else:
        raw = _cv2_read(p, cv2.IMREAD_UNCHANGED)
        image = _decode_display(raw, p)
    return np.ascontiguousarray(check_radiance(image, source=str(p)), dtype=np.float32)


def _cv2_read(path: Path, flags: int) -> NDArray[np.generic]:
    # OpenCV logs decoder errors to stderr and returns None; the InputError below says it in one line.
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        raw = cv2.imread(str(path), flags)
    finally:
        cv2.utils.logging.setLogLevel(level)
    if raw is None:
        raise InputError(f"{path}: unreadable or truncated image file")
    return np.asarray(raw)


def _decode_display(raw: NDArray[np.generic], path: Path) -> NDArray[np.float32]:
    if raw.ndim != 3 or raw.shape[2] not in (3, 4):
        channels = raw.shape[2] if raw.ndim == 3 else 1
        raise InputError(f"{path}: an environment map needs 3 channels (RGB), the file has {channels}")
    if raw.dtype == np.uint8:
        full = 255.0
    elif raw.dtype == np.uint16:
        full = 65535.0
    else:
        raise InputError(f"{path}: expected 8- or 16-bit samples, got {raw.dtype}")
    rgb = raw[..., 2::-1].astype(np.float64) / full  # BGR(A) -> RGB
    return srgb_to_linear(rgb).astype(np.float32)


@contextlib.contextmanager
def _quiet_library_output() -> Iterator[None]:
    """Send what the OpenEXR C++ library prints on a bad file to /dev/null: the error we raise says it."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def _read_exr(path: Path) -> NDArray[np.float32]:
    try:
        with _quiet_library_output(), OpenEXR.File(str(path), separate_channels=True) as exr:
            channels = exr.channels()
            missing = [c for c in "RGB" if c not in channels]
            if missing:
                raise InputError(
                    f"{path}: an environment map needs R, G and B channels; the file has "
                    f"{', '.join(sorted(channels)) or 'none'}"
                )
            planes = [np.asarray(channels[c].pixels, dtype=np.float32) for c in "RGB"]
    except InputError:
        raise
    except Exception:  # the binding raises RuntimeError, ValueError, ... for damaged files, with
        # messages about "parts" and "chunk leaders" that do not help a user
        raise InputError(f"{path}: unreadable or truncated OpenEXR file") from None
    if planes[0].ndim != 2 or any(p.shape != planes[0].shape for p in planes):
        raise InputError(
            f"{path}: R, G and B channels differ in size (subsampled channels are not supported)"
        )
    return np.stack(planes, axis=-1)


def read_alpha(path: str | Path) -> NDArray[np.float32] | None:
    """The A channel ``(H, W)`` of an ``.exr`` or the alpha of an RGBA ``.png`` (0..1), or None if it has
    none; InputError naming ``path`` for an unreadable file."""
    p = Path(path)
    if p.suffix.lower() == ".exr":
        try:
            with _quiet_library_output(), OpenEXR.File(str(p), separate_channels=True) as exr:
                channels = exr.channels()
                return np.asarray(channels["A"].pixels, dtype=np.float32) if "A" in channels else None
        except Exception:  # as _read_exr: the binding's messages do not help a user
            raise InputError(f"{p}: unreadable or truncated OpenEXR file") from None
    raw = _cv2_read(p, cv2.IMREAD_UNCHANGED)
    if raw.ndim != 3 or raw.shape[2] != 4:
        return None
    top = 65535.0 if raw.dtype == np.uint16 else 255.0  # PNG alpha: 8 or 16 bits
    return np.asarray(raw[..., 3], dtype=np.float32) / np.float32(top)


def check_alpha(alpha: ArrayLike, shape: tuple[int, ...], *, source: str) -> NDArray[np.float32]:
    """``alpha`` as float32 of ``shape`` (H, W), every value finite and in [0, 1]; InputError naming
    ``source`` if not."""
    a = np.asarray(alpha, dtype=np.float32)
    if a.shape != tuple(shape):
        raise InputError(f"{source}: alpha has shape {a.shape}, expected {tuple(shape)}")
    if not np.all(np.isfinite(a)) or (a.size and (a.min() < 0.0 or a.max() > 1.0)):
        raise InputError(f"{source}: alpha must be finite and within [0, 1]")
    return a


def write_envmap(path: str | Path, image: ArrayLike, *, alpha: ArrayLike | None = None) -> Path:
    """Write ``image`` (``(H, W, 3)`` linear radiance) to ``.exr`` (float32, ZIP), ``.hdr`` or ``.png``.

    Refuses NaN/Inf and negative radiance. PNG is an 8-bit sRGB preview clipped to [0, 1].
    ``alpha`` (``(H, W)``, 0..1; EXR only): written as the A channel. OpenEXR's colour is premultiplied by
    it, so ``image`` should be too. Returns the path written.
    """
    p = Path(path)
    suffix = _suffix(p, WRITE_SUFFIXES, "write")
    a = check_radiance(image, source=f"{p} (image to write)")
    if not p.parent.is_dir():
        raise InputError(f"{p}: the folder {p.parent} does not exist")
    if alpha is not None and suffix != ".exr":
        raise InputError(f"{p}: an alpha channel is written to .exr only")
    if suffix == ".exr":
        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        pixels = np.ascontiguousarray(a, dtype=np.float32)
        channels = {c: np.ascontiguousarray(pixels[..., i]) for i, c in enumerate("RGB")}
        if alpha is not None:
            channels["A"] = np.ascontiguousarray(check_alpha(alpha, a.shape[:2], source=str(p)))
        try:
            with OpenEXR.File(header, channels) as exr:
                exr.write(str(p))
        except (RuntimeError, OSError) as exc:
            raise InputError(f"{p}: could not write the OpenEXR file ({exc})") from None
        return p
    if suffix == ".hdr":
        data = np.ascontiguousarray(a[..., ::-1], dtype=np.float32)
    else:
        data = np.round(linear_to_srgb(a[..., ::-1]) * 255.0).astype(np.uint8)
    if not cv2.imwrite(str(p), data):
        raise InputError(f"{p}: could not write the file")
    return p
