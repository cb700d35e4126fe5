"""What ``cv2.VideoCapture`` needs around it: the kind of a source, the backends' exposure units, RGB frames,
and calls into a backend that may block.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from enum import StrEnum
from typing import Any, Generic, TypeVar

import cv2
import numpy as np
from numpy.typing import NDArray

from dualstage.instrument.errors import DeviceError

T = TypeVar("T")

#: V4L2's absolute exposure control counts in units of 100 microseconds.
V4L2_EXPOSURE_UNIT = 100e-6

#: ``CAP_PROP_AUTO_EXPOSURE`` value that puts a V4L2 camera in manual exposure (V4L2_EXPOSURE_MANUAL).
V4L2_MANUAL_EXPOSURE = 1


class SourceKind(StrEnum):
    """What a capture source is, which decides how timestamps and settings behave."""

    DEVICE = "device"  # a camera by index: live, settings through the backend
    STREAM = "stream"  # a URL: live, settings through the backend where it has any
    FILE = "file"  # a recorded video or an image sequence: plays back, settings fixed by the recording


def source_kind(source: int | str) -> SourceKind:
    """A device index is a camera, ``scheme://...`` a stream, anything else a file (or ``%d`` sequence)."""
    if isinstance(source, int):
        return SourceKind.DEVICE
    return SourceKind.STREAM if "://" in source else SourceKind.FILE


def open_capture(source: int | str) -> cv2.VideoCapture:
    """Open ``source`` with the backend OpenCV picks; may block (a network stream)."""
    return cv2.VideoCapture(source)


def exposure_to_backend(backend: str, seconds: float) -> float | None:
    """``seconds`` in the unit of ``backend``'s ``CAP_PROP_EXPOSURE``, or None where the unit is unknown."""
    if backend == "V4L2":
        return seconds / V4L2_EXPOSURE_UNIT
    if backend in ("DSHOW", "MSMF"):
        return math.log2(seconds)
    return None


def exposure_from_backend(backend: str, value: float) -> float:
    """A ``CAP_PROP_EXPOSURE`` reading of ``backend`` in seconds; NaN where unknown or not reported."""
    if backend == "V4L2":
        return value * V4L2_EXPOSURE_UNIT if value > 0 else math.nan
    if backend in ("DSHOW", "MSMF"):
        return math.pow(2.0, value)
    return math.nan


class BlockingCall(Generic[T]):
    """``fn()`` in a daemon thread, so that a caller can stop waiting for a backend that blocks.

    A result that arrives after the caller gave up goes to the cleanup given to ``abandon``.
    """

    def __init__(self, fn: Callable[[], T], name: str) -> None:
        self._fn = fn
        self._done = threading.Event()
        self._lock = threading.Lock()
        self._result: tuple[T] | None = None
        self._error: Exception | None = None
        self._cleanup: Callable[[T], None] | None = None
        threading.Thread(target=self._run, name=name, daemon=True).start()

    def _run(self) -> None:
        try:
            value = self._fn()
        except Exception as exc:  # handed to the caller by result()
            with self._lock:
                self._error = exc
                self._done.set()
            return
        with self._lock:
            self._result = (value,)
            self._done.set()
            cleanup = self._cleanup
        if cleanup is not None:
            cleanup(value)

    def wait(self, timeout: float) -> bool:
        return self._done.wait(max(timeout, 0.0))

    def result(self) -> T:
        if self._error is not None:
            raise self._error
        assert self._result is not None, "result() before the call finished"
        return self._result[0]

    def abandon(self, cleanup: Callable[[T], None]) -> None:
        with self._lock:
            if not self._done.is_set():
                self._cleanup = cleanup
                return
        if self._result is not None:
            cleanup(self._result[0])


def to_rgb(image: NDArray[Any], device: str) -> NDArray[np.uint8]:
    """An OpenCV frame (grey, BGR or BGRA, uint8) as contiguous RGB, shape (H, W, 3)."""
    if image.dtype != np.uint8:
        raise DeviceError(device, "grab", f"the backend delivers {image.dtype} samples, not uint8")
    channels = 1 if image.ndim == 2 else image.shape[2]
    codes = {1: cv2.COLOR_GRAY2RGB, 3: cv2.COLOR_BGR2RGB, 4: cv2.COLOR_BGRA2RGB}
    if image.ndim not in (2, 3) or channels not in codes:
        raise DeviceError(device, "grab", f"the backend delivers frames of shape {image.shape}")
    return np.ascontiguousarray(cv2.cvtColor(image, codes[channels]), dtype=np.uint8)
