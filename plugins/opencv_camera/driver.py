"""``OpenCVCamera``: the ``Camera`` protocol over ``cv2.VideoCapture``.

Frames are RGB, shape (H, W, 3), uint8 (``bit_depth`` 8): OpenCV's BGR (or grey, or BGRA) is converted here.
Every backend call runs in a worker thread, so that ``timeout`` holds even when the backend blocks (a camera
that was unplugged, a stream that stalls). One lock keeps the calls on a capture one at a time, because a
``VideoCapture`` is not thread-safe; a call that ran past its timeout keeps it until the backend returns.

Exposure and gain go through ``CAP_PROP_EXPOSURE`` and ``CAP_PROP_GAIN``. The unit of ``CAP_PROP_EXPOSURE``
depends on the backend: this driver knows V4L2 (100 microseconds) and DirectShow / Media Foundation (log2 of
seconds), and elsewhere refuses to set an exposure rather than guess. The gain is the backend's raw value.
A video file keeps the exposure and gain it was recorded with (declared through the options, else its frame
period and 1): they cannot be changed, and ``describe()`` says where each value came from.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple, TypeVar

import cv2
import numpy as np
from numpy.typing import NDArray

from dualstage.instrument.devices import DEFAULT_TIMEOUT, Frame, FrameMetadata, TriggerMode
from dualstage.instrument.errors import CommandRefused, DeviceDisconnected, DeviceError, DeviceTimeout
from dualstage.instrument.limits import CameraLimits

from .capture import (
    V4L2_MANUAL_EXPOSURE,
    BlockingCall,
    SourceKind,
    exposure_from_backend,
    exposure_to_backend,
    open_capture,
    source_kind,
    to_rgb,
)

T = TypeVar("T")

#: The sample value at which an 8-bit frame clips.
CLIP_LEVEL = 255

#: OpenCV cannot report a camera's ranges: these limits only keep out nonsense. The backend clamps or refuses
#: the rest, and the value read back is the one reported.
LIVE_LIMITS = CameraLimits(exposure_min=1e-6, exposure_max=60.0, gain_min=0.0, gain_max=math.inf)


class _Capture(NamedTuple):
    image: NDArray[np.uint8] | None  # RGB; None when the backend returned no frame
    position_ms: float  # a file's position of this frame, ms; NaN for live sources
    started: float  # time.monotonic() when the read began


class OpenCVCamera:
    """A camera, stream or video file read through ``cv2.VideoCapture``; software trigger only.

    Parameters
    ----------
    source : int, str or path
        A camera index (0 is the first camera), a stream URL, or a video file (or ``name%03d.png`` sequence).
    exposure : float, optional
        Seconds. A camera or stream gets it at ``connect``; for a file it declares the exposure the recording
        was made with (default: the frame period, the longest it can have been).
    gain : float, optional
        A camera or stream gets it at ``connect`` (the backend's ``CAP_PROP_GAIN`` units); for a file it
        declares the recording's gain (default 1).
    """

    def __init__(
        self,
        source: int | str | os.PathLike[str],
        *,
        exposure: float | None = None,
        gain: float | None = None,
    ) -> None:
        self._source: int | str = source if isinstance(source, int) else os.fspath(source)
        self._kind = source_kind(self._source)
        self._requested_exposure = exposure
        self._requested_gain = gain
        self._cap: cv2.VideoCapture | None = None
        self._io = threading.Lock()
        self._backend = ""
        self._shape: tuple[int, int, int] = (0, 0, 3)
        self._limits = LIVE_LIMITS
        self._exposure = math.nan if exposure is None else float(exposure)
        self._gain = math.nan if gain is None else float(gain)
        self._exposure_origin = self._gain_origin = "not connected yet"
        self._frame_rate = math.nan
        self._frame_count: int | None = None
        self._t0 = 0.0
        self._index = 0
        self._pending: _Capture | None = None  # a file's first frame, read at connect to learn the shape

    # -- what the Camera protocol reads (getters never raise: isinstance() on a Protocol calls them) ------

    @property
    def name(self) -> str:
        return f"opencv camera {self._source}"

    @property
    def connected(self) -> bool:
        return self._cap is not None

    @property
    def shape(self) -> tuple[int, int, int]:
        """(height, width, 3), learned from the first frame at ``connect``; (0, 0, 3) before."""
        return self._shape

    @property
    def bit_depth(self) -> int:
        return 8

    @property
    def limits(self) -> CameraLimits:
        return self._limits

    @property
    def exposure(self) -> float:
        """Seconds; NaN while unknown (before ``connect``, or a backend whose unit this driver lacks)."""
        return self._exposure

    @property
    def gain(self) -> float:
        return self._gain

    @property
    def trigger_mode(self) -> TriggerMode:
        return TriggerMode.SOFTWARE

    # -- connection ---------------------------------------------------------------------------------------

    def connect(self, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        """Open the source and read one frame to learn the shape; ``DeviceDisconnected`` if it cannot."""
        if self._cap is not None:
            return
        deadline = time.monotonic() + timeout
        opening = BlockingCall(lambda: open_capture(self._source), f"{self.name}: connect")
        if not opening.wait(timeout):
            opening.abandon(lambda cap: cap.release())
            raise DeviceTimeout(self.name, "connect", f"{self._source!r} did not open within {timeout:g} s")
        try:
            cap = opening.result()
        except Exception as exc:  # OpenCV raises cv2.error on some malformed sources
            raise DeviceDisconnected(self.name, "connect", f"cannot open {self._source!r}: {exc}") from exc
        if not cap.isOpened():
            cap.release()
            raise DeviceDisconnected(self.name, "connect", self._why_not_opened())
        self._cap, self._index, self._t0 = cap, 0, time.monotonic()
        try:
            self._backend = cap.getBackendName()
            first = self._call("connect", deadline - time.monotonic(), self._read_frame)
            if first.image is None:
                raise DeviceDisconnected(self.name, "connect", f"{self._source!r} opened but gave no frame")
            height, width, channels = first.image.shape
            self._shape = (height, width, channels)
            if self._kind is SourceKind.FILE:
                self._pending = first
                self._setup_file(cap)
            else:
                self._setup_live(deadline)
        except BaseException:
            self.close()
            raise

    def _why_not_opened(self) -> str:
        if self._kind is SourceKind.DEVICE:
            return f"cannot open camera index {self._source} (no such camera, or it is in use)"
        source = str(self._source)
        if self._kind is SourceKind.FILE and "%" not in source and not Path(source).exists():
            return f"cannot open {self._source!r}: no such file"
        return f"cannot open {self._source!r}"

    def _setup_file(self, cap: cv2.VideoCapture) -> None:
        fps = cap.get(cv2.CAP_PROP_FPS)
        count = cap.get(cv2.CAP_PROP_FRAME_COUNT)
        self._frame_rate = fps if fps > 0 else math.nan
        self._frame_count = int(count) if count > 0 else None
        if self._requested_exposure is not None:
            self._exposure_origin = "declared by the exposure option (a file keeps its recorded exposure)"
        elif fps > 0:
            self._exposure = 1.0 / fps
            self._exposure_origin = "the frame period: the file records no exposure, and it cannot be longer"
        else:
            self._exposure_origin = "unknown: the file records neither exposure nor frame rate"
        if self._requested_gain is None:
            self._gain, self._gain_origin = 1.0, "assumed 1: the file records no gain"
        else:
            self._gain_origin = "declared by the gain option (a video file keeps its recorded gain)"
        exposure = self._exposure if math.isfinite(self._exposure) else 0.0
        self._limits = CameraLimits(exposure, exposure, self._gain, self._gain)

    def _setup_live(self, deadline: float) -> None:
        fps = self._call("connect", deadline - time.monotonic(), lambda cap: cap.get(cv2.CAP_PROP_FPS))
        self._frame_rate = fps if fps > 0 else math.nan
        if self._requested_exposure is not None:
            self.set_exposure(self._requested_exposure, timeout=deadline - time.monotonic())
        else:
            raw = self._call("connect", deadline - time.monotonic(), lambda c: c.get(cv2.CAP_PROP_EXPOSURE))
            self._exposure = exposure_from_backend(self._backend, raw)
            self._exposure_origin = (
                "read from the camera"
                if math.isfinite(self._exposure)
                else f"unknown: the {self._backend} backend does not report it in a unit this driver knows"
            )
        if self._requested_gain is not None:
            self.set_gain(self._requested_gain, timeout=deadline - time.monotonic())
        else:
            raw = self._call("connect", deadline - time.monotonic(), lambda c: c.get(cv2.CAP_PROP_GAIN))
            self._gain = raw if raw >= 0 else math.nan
            self._gain_origin = "read from the camera" if raw >= 0 else "unknown: the backend reports none"

    def close(self) -> None:
        """Release the capture; a read still blocked in the backend releases it when it returns."""
        cap, self._cap, self._pending = self._cap, None, None
        if cap is None:
            return
        if self._io.acquire(blocking=False):
            try:
                cap.release()
            finally:
                self._io.release()
            return

        def release_when_free() -> None:
            with self._io:
                cap.release()

        threading.Thread(target=release_when_free, name=f"{self.name}: close", daemon=True).start()

    def describe(self) -> dict[str, Any]:
        def number(value: float) -> float | None:
            return value if math.isfinite(value) else None

        return {
            "driver": "opencv-camera",
            "model": "OpenCV VideoCapture",
            "opencv_version": cv2.__version__,
            "source": self._source,
            "source_kind": self._kind.value,
            "backend": self._backend or None,
            "shape": list(self._shape),
            "bit_depth": self.bit_depth,
            "frame_rate": number(self._frame_rate),
            "frame_count": self._frame_count,
            "exposure": number(self._exposure),
            "exposure_origin": self._exposure_origin,
            "gain": number(self._gain),
            "gain_origin": self._gain_origin,
            "trigger": TriggerMode.SOFTWARE.value,
        }

    # -- settings -------------------------------------------------------------------------------------------

    def set_exposure(self, seconds: float, *, timeout: float = DEFAULT_TIMEOUT) -> float:
        """Set the exposure, seconds; returns the value the camera reads back."""
        operation = f"set exposure {seconds!r} s"
        self._require(operation)
        if self._kind is SourceKind.FILE:
            return self._fixed_by_recording(operation, "exposure", seconds, self._exposure)
        value = self._limits.check_exposure(self.name, seconds)
        raw = exposure_to_backend(self._backend, value)
        if raw is None:
            raise CommandRefused(
                self.name, operation, f"the unit of the {self._backend} backend's exposure is not known"
            )

        def manual(cap: cv2.VideoCapture) -> None:
            if self._backend == "V4L2":  # a V4L2 camera ignores the exposure while on auto
                cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, V4L2_MANUAL_EXPOSURE)

        read_back = self._set_property(
            operation, cv2.CAP_PROP_EXPOSURE, raw, what="exposure", timeout=timeout, prepare=manual
        )
        self._exposure = exposure_from_backend(self._backend, read_back)
        self._exposure_origin = "set on the camera (the value it read back)"
        return self._exposure

    def set_gain(self, gain: float, *, timeout: float = DEFAULT_TIMEOUT) -> float:
        """Set the gain (the backend's units); returns the value the camera reads back."""
        operation = f"set gain {gain!r}"
        self._require(operation)
        if self._kind is SourceKind.FILE:
            return self._fixed_by_recording(operation, "gain", gain, self._gain)
        value = self._limits.check_gain(self.name, gain)
        self._gain = self._set_property(operation, cv2.CAP_PROP_GAIN, value, what="gain", timeout=timeout)
        self._gain_origin = "set on the camera (the value it read back)"
        return self._gain

    def set_trigger(self, mode: TriggerMode, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        """Only ``TriggerMode.SOFTWARE``: an OpenCV capture has no trigger input."""
        mode = TriggerMode(mode)
        if mode is not TriggerMode.SOFTWARE:
            raise CommandRefused(
                self.name, f"set trigger {mode.value}", "an OpenCV capture takes the software trigger only"
            )

    def _fixed_by_recording(self, operation: str, what: str, requested: float, current: float) -> float:
        if math.isclose(float(requested), current, rel_tol=1e-9):
            return current
        raise CommandRefused(
            self.name, operation, f"a video file keeps the {what} it was recorded with ({current:g})"
        )

    def _set_property(
        self,
        operation: str,
        prop: int,
        raw: float,
        *,
        what: str,
        timeout: float,
        prepare: Callable[[cv2.VideoCapture], None] | None = None,
    ) -> float:
        def apply(cap: cv2.VideoCapture) -> tuple[bool, float, float]:
            if prepare is not None:
                prepare(cap)
            before = cap.get(prop)
            accepted = cap.set(prop, raw)
            return accepted, before, cap.get(prop)

        accepted, before, after = self._call(operation, timeout, apply)
        ignored = after == before and not math.isclose(after, raw, rel_tol=1e-6, abs_tol=1e-9)
        if not accepted or ignored:
            raise CommandRefused(
                self.name, operation, f"the {self._backend} backend does not support setting the {what}"
            )
        return after

    # -- frames ---------------------------------------------------------------------------------------------

    def grab(self, *, timeout: float = DEFAULT_TIMEOUT) -> Frame:
        """Read the next frame; ``DeviceTimeout`` if the backend does not deliver it within ``timeout``.

        ``DeviceDisconnected`` at the end of a video file, or when a camera or stream gives no more frames.
        """
        self._require("grab")
        captured, self._pending = self._pending, None
        if captured is None:
            captured = self._call("grab", timeout, self._read_frame)
        if captured.image is None:
            live = "no frame from the source (unplugged?)"
            reason = "end of file" if self._kind is SourceKind.FILE else live
            raise DeviceDisconnected(self.name, "grab", reason)
        image = captured.image
        if image.shape != self._shape:
            raise DeviceError(self.name, "grab", f"frame of shape {image.shape}, expected {self._shape}")
        if self._kind is SourceKind.FILE:
            timestamp = captured.position_ms / 1000.0
        else:
            timestamp = captured.started - self._t0
        meta = FrameMetadata(
            index=self._index,
            timestamp=timestamp,
            exposure=self._exposure,
            gain=self._gain,
            saturated_fraction=np.count_nonzero(image == CLIP_LEVEL) / image.size,
            trigger=TriggerMode.SOFTWARE,
            extra={"source_kind": self._kind.value},
        )
        self._index += 1
        return Frame(image=image, meta=meta)

    def _read_frame(self, cap: cv2.VideoCapture) -> _Capture:
        started = time.monotonic()
        ok, image = cap.read()
        position = cap.get(cv2.CAP_PROP_POS_MSEC) if self._kind is SourceKind.FILE else math.nan
        if not ok or image is None:
            return _Capture(None, position, started)
        return _Capture(to_rgb(np.asarray(image), self.name), position, started)

    # -- plumbing -------------------------------------------------------------------------------------------

    def _require(self, operation: str) -> cv2.VideoCapture:
        if self._cap is None:
            raise DeviceDisconnected(self.name, operation, "not connected")
        return self._cap

    def _call(self, operation: str, timeout: float, fn: Callable[[cv2.VideoCapture], T]) -> T:
        """``fn(capture)`` in a worker thread under the capture's lock, within ``timeout`` seconds."""
        cap = self._require(operation)
        start = time.monotonic()
        if not self._io.acquire(timeout=max(timeout, 0.0)):
            raise DeviceTimeout(self.name, operation, f"the backend is still busy after {timeout:g} s")

        def locked() -> T:
            try:
                return fn(cap)
            finally:
                self._io.release()

        call = BlockingCall(locked, f"{self.name}: {operation}")
        if not call.wait(timeout - (time.monotonic() - start)):
            raise DeviceTimeout(self.name, operation, f"no answer from the backend within {timeout:g} s")
        try:
            return call.result()
        except DeviceError:
            raise
        except Exception as exc:  # cv2.error and the like: still a failure of this device
            raise DeviceError(self.name, operation, f"{type(exc).__name__}: {exc}") from exc
