"""``BaslerCamera``: the ``Camera`` protocol over a Basler camera through pypylon (pylon's ``InstantCamera``).

Frames are RGB, shape (H, W, 3) (``pixel_formats.to_rgb``), ``uint8`` for 8-bit formats and ``uint16``
holding ``bit_depth``-bit samples otherwise. Every exposure is triggered, one frame per trigger: by
``grab`` itself (software trigger) or by a pulse on the input line the galvo controller drives (hardware).

Grabbing runs all the time the camera is connected, with ``GrabStrategy_OneByOne`` and ``buffers`` buffers:
frames queue in arrival order and none is dropped for being late (the latest-image strategies would
discard them silently). A frame's ``index`` comes from its block ID (``frame_counter``): a frame the camera
sent that never arrived, or arrived incomplete, leaves a gap. With the software trigger such a lost frame
is a ``DeviceTimeout`` (the engine grabs again and counts the attempt); with the hardware trigger the gap is
left for the plan, which takes that point again by software. Frames that arrive after their grab gave up
are discarded before the next software trigger, so that no frame is ever handed out for the wrong point.

A camera that is removed (unplugged, its link or power lost: pylon's removal notice) is
``DeviceDisconnected`` and released; ``connect`` opens it again with the same settings. pylon's own
timeouts bound every call; opening runs in a worker thread so that ``connect``'s timeout holds.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Iterator
from typing import Any

from pypylon import genicam, pylon

from dualstage.instrument.devices import DEFAULT_TIMEOUT, Frame, FrameMetadata, TriggerMode
from dualstage.instrument.errors import DeviceDisconnected, DeviceError, DeviceTimeout
from dualstage.instrument.limits import CameraLimits

from . import configuration, nodes
from .discovery import open_camera, release
from .frame_counter import BlockIds, FrameCounter
from .grab_result import Grabbed, retrieve
from .pixel_formats import PixelFormat, saturated_fraction, to_rgb
from .settings import BaslerSettings

#: Before ``connect`` the ranges are unknown (the camera reports them): nothing is refused yet.
UNKNOWN_LIMITS = CameraLimits(0.0, math.inf, 0.0, math.inf)

#: GigE cameras count timestamps at this feature's rate; USB 3 cameras in nanoseconds.
TICK_FREQUENCY_NODES = ("GevTimestampTickFrequency", "TimestampTickFrequency")
NANOSECONDS = 1e9


def _ms(seconds: float) -> int:
    """A timeout for pylon, whole milliseconds, at least 0."""
    return max(0, math.ceil(seconds * 1000.0))


class BaslerCamera:
    """A Basler camera through pylon; see the module docstring and ``settings.BaslerSettings``."""

    def __init__(self, settings: BaslerSettings) -> None:
        self._settings = settings
        self._camera: Any = None
        self._io = threading.RLock()
        self._format: PixelFormat | None = settings.pixel_format
        roi = settings.roi
        self._size = (roi.height, roi.width) if roi.height and roi.width else (0, 0)
        self._limits = UNKNOWN_LIMITS
        self._exposure = math.nan if settings.exposure is None else settings.exposure
        self._gain = math.nan if settings.gain is None else settings.gain
        # Features by name, looked up at each use: a node object must not outlive its camera's node map.
        self._exposure_name = configuration.EXPOSURE_NODES[0]
        self._gain_name: str | None = None  # None: the camera has no gain in dB
        self._black_level: float | None = settings.black_level
        self._trigger = TriggerMode.SOFTWARE
        self._identity: dict[str, Any] = {}
        self._ids = BlockIds()
        self._counter = FrameCounter(self._ids)
        self._base = 0  # frames since connect before this grab session (software trigger)
        self._since_connect = 0
        self._tick_hz = NANOSECONDS
        self._t0 = 0.0
        self._lost = 0  # frames that arrived incomplete
        self._late = 0  # frames discarded because they arrived after their grab gave up
        self._removed = 0  # removals seen since the driver was made

    # -- what the Camera protocol reads (cheap, never raise) --------------------------------------------

    @property
    def name(self) -> str:
        return f"basler camera {self._settings.selector.text()}"

    @property
    def connected(self) -> bool:
        return self._camera is not None

    @property
    def shape(self) -> tuple[int, int, int]:
        """(height, width, 3): the region read at ``connect`` (before: the options', or (0, 0, 3))."""
        return (*self._size, 3)

    @property
    def bit_depth(self) -> int:
        """Bits used in each sample: the pixel format's (8 before ``connect`` unless the option gives it)."""
        return self._format.bits if self._format is not None else 8

    @property
    def saturation(self) -> int:
        """The sample value at which a pixel clips, ``2**bit_depth - 1``."""
        return (1 << self.bit_depth) - 1

    @property
    def limits(self) -> CameraLimits:
        """Exposure (s) and gain (multiplier) ranges read from the camera's node map at ``connect``."""
        return self._limits

    @property
    def exposure(self) -> float:
        """Seconds, as the camera read it back; NaN before ``connect`` unless the option gives it."""
        return self._exposure

    @property
    def gain(self) -> float:
        return self._gain

    @property
    def trigger_mode(self) -> TriggerMode:
        return self._trigger

    @property
    def frames_lost(self) -> int:
        """Frames lost since the driver was made: arrived incomplete, or never arrived (block ID gaps)."""
        return self._lost + self._counter.missed

    @property
    def instant_camera(self) -> Any:
        """The open ``pylon.InstantCamera`` (None when not connected): for features this driver does not
        set, and for the emulator's test hooks (``emulator.py``)."""
        return self._camera

    # -- connection -------------------------------------------------------------------------------------

    def connect(self, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        """Open the camera, apply the settings (and, after a reconnect, the last exposure and gain set),
        and start grabbing on the software trigger; ``DeviceDisconnected`` or ``DeviceTimeout``."""
        with self._io:
            if self._camera is not None:
                return
            camera = open_camera(self._settings.selector, self.name, timeout)
            self._camera = camera
            try:
                self._configure(camera)
            except BaseException:
                self.close()
                raise

    def _configure(self, camera: Any) -> None:
        settings, name = self._settings, self.name
        with nodes.pylon_errors(name, "connect"):
            info = camera.GetDeviceInfo()
            self._identity = {
                "model": info.GetModelName(),
                "serial": info.GetSerialNumber(),
                "vendor": info.GetVendorName(),
                "device_class": info.GetDeviceClass(),
                "user_name": info.GetUserDefinedName() or None,
                "firmware": nodes.read(nodes.feature(camera, "DeviceFirmwareVersion")),
            }
            self._ids = BlockIds.for_device_class(info.GetDeviceClass())
            tick = nodes.read(nodes.first_of(camera, TICK_FREQUENCY_NODES))
            self._tick_hz = float(tick) if tick else NANOSECONDS
        self._format = configuration.apply_format(camera, name, settings.pixel_format)
        self._size = configuration.apply_roi(camera, name, settings.roi)
        self._black_level = configuration.apply_black_level(camera, name, settings.black_level)
        exposure, low, high = configuration.exposure_range(camera, name)
        self._exposure_name = nodes.node_name(exposure)
        gain, gain_low, gain_high = configuration.gain_range(camera)
        self._gain_name = None if gain is None else nodes.node_name(gain)
        del exposure, gain
        self._limits = CameraLimits(low, high, gain_low, gain_high)
        with nodes.pylon_errors(name, "connect"):
            camera.MaxNumBuffer.SetValue(settings.buffers)
        # What to set: the option, or the last value set before a reconnect (NaN: keep the camera's).
        if math.isfinite(self._exposure):
            self.set_exposure(self._exposure)
        self._exposure = self._read_exposure()
        if math.isfinite(self._gain):
            self.set_gain(self._gain)
        self._gain = self._read_gain()
        self._since_connect, self._t0 = 0, time.monotonic()
        self._start(TriggerMode.SOFTWARE)

    def close(self) -> None:
        """Stop grabbing and release the camera; safe twice and when never connected."""
        with self._io:
            camera, self._camera = self._camera, None
            if camera is None:
                return
            try:
                if camera.IsGrabbing():
                    camera.StopGrabbing()
            except genicam.GenericException:
                pass  # a removed camera cannot be stopped; releasing it is what matters
            finally:
                release(camera)

    def describe(self) -> dict[str, Any]:
        def number(value: float | None) -> float | None:
            return value if value is not None and math.isfinite(value) else None

        settings = self._settings
        fmt = self._format
        return {
            "driver": "basler-camera",
            "selector": settings.selector.text(),
            **self._identity,
            "pylon_version": pylon.GetPylonVersionString(),
            "pixel_format": fmt.name if fmt is not None else None,
            "shape": list(self.shape),
            "bit_depth": self.bit_depth,
            "saturation_dn": self.saturation,
            "black_level": number(self._black_level),
            "exposure": number(self._exposure),
            "exposure_range_s": [number(self._limits.exposure_min), number(self._limits.exposure_max)],
            "gain": number(self._gain),
            "gain_range": [number(self._limits.gain_min), number(self._limits.gain_max)],
            "gain_unit": "multiplier (the camera's Gain in dB is 20 log10 of it)"
            if self._gain_name is not None or self._camera is None
            else "fixed at 1: the camera has no Gain in dB",
            "trigger": self._trigger.value,
            "trigger_line": settings.trigger_line,
            "trigger_edge": settings.trigger_edge.value,
            "buffers": settings.buffers,
            "grab_strategy": "OneByOne",
            "frame_counter": "block ID",
            "frames_lost": self.frames_lost,
            "frames_late": self._late,
            "removals": self._removed,
        }

    # -- settings ---------------------------------------------------------------------------------------

    def set_exposure(self, seconds: float, *, timeout: float = DEFAULT_TIMEOUT) -> float:
        """Set the exposure, seconds, within ``limits``; returns the camera's value (its increment)."""
        del timeout  # a feature write is bounded by pylon's own transport timeout
        operation = f"set exposure {seconds!r} s"
        with self._io:
            self._require(operation)
            value = self._limits.check_exposure(self.name, seconds)
            with self._device_errors(operation):
                read_back = nodes.write(
                    self.name,
                    self._node(self._exposure_name),
                    value / configuration.MICROSECOND,
                    what="exposure",
                )
            self._exposure = float(read_back) * configuration.MICROSECOND
            return self._exposure

    def set_gain(self, gain: float, *, timeout: float = DEFAULT_TIMEOUT) -> float:
        """Set the gain, a multiplier within ``limits`` (the camera's ``Gain`` in dB); returns its value."""
        del timeout
        operation = f"set gain {gain!r}"
        with self._io:
            self._require(operation)
            value = self._limits.check_gain(self.name, gain)
            if self._gain_name is None:  # limits [1, 1]: nothing to set
                self._gain = value
                return value
            with self._device_errors(operation):
                nodes.write(self.name, self._node(self._gain_name), configuration.to_db(value), what="gain")
            self._gain = self._read_gain()
            return self._gain

    def _read_gain(self) -> float:
        if self._gain_name is None:
            return 1.0
        return configuration.from_db(float(nodes.read(self._node(self._gain_name))))

    def _read_exposure(self) -> float:
        return float(nodes.read(self._node(self._exposure_name))) * configuration.MICROSECOND

    def _node(self, name: str) -> Any:
        return nodes.feature(self._camera, name)

    def set_trigger(self, mode: TriggerMode, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        """Switch between the software trigger and the hardware one (``trigger_line``, ``trigger_edge``).

        Grabbing restarts, so with ``HARDWARE`` frame indices count the pulses from 0 (a waveform's k-th
        point is index k); back on ``SOFTWARE`` they go on counting since ``connect``."""
        del timeout
        mode = TriggerMode(mode)
        with self._io:
            self._require(f"set trigger {mode.value}")
            self._start(mode)

    def _start(self, mode: TriggerMode) -> None:
        camera = self._camera
        with self._device_errors(f"set trigger {mode.value}"):
            if camera.IsGrabbing():
                camera.StopGrabbing()
            configuration.apply_trigger(camera, self.name, mode, self._settings)
            camera.StartGrabbing(pylon.GrabStrategy_OneByOne)
        self._trigger = mode
        missed = self._counter.missed
        self._counter = FrameCounter(self._ids)
        self._counter.missed = missed  # the lost frames stay counted over sessions
        self._base = self._since_connect

    # -- frames -----------------------------------------------------------------------------------------

    def grab(self, *, timeout: float = DEFAULT_TIMEOUT) -> Frame:
        """Software trigger: expose now and return the frame; hardware: the next triggered frame.

        ``DeviceTimeout`` when none arrives within ``timeout`` seconds, or (software trigger) when the frame
        was lost on the way; ``DeviceDisconnected`` when the camera was removed."""
        with self._io:
            self._require("grab")
            deadline = time.monotonic() + timeout
            with self._device_errors("grab"):
                if self._trigger is TriggerMode.SOFTWARE:
                    return self._software_frame(deadline, timeout)
                return self._triggered_frame(deadline, timeout)

    def _software_frame(self, deadline: float, timeout: float) -> Frame:
        camera = self._camera
        self._discard_late()
        ready_ms = _ms(deadline - time.monotonic())
        if not camera.WaitForFrameTriggerReady(ready_ms, pylon.TimeoutHandling_Return):
            reason = f"the camera was not ready for a trigger within {timeout:g} s"
            raise DeviceTimeout(self.name, "grab", reason)
        started = time.monotonic()
        camera.ExecuteSoftwareTrigger()
        grabbed = retrieve(camera, _ms(deadline - time.monotonic()))
        if grabbed is None:
            raise DeviceTimeout(self.name, "grab", f"no frame within {timeout:g} s of the trigger")
        index = self._count(grabbed)
        if not grabbed.succeeded:
            self._lost += 1
            raise DeviceTimeout(self.name, "grab", f"frame {index} lost on the way ({grabbed.error})")
        return self._frame(grabbed, index, started)

    def _triggered_frame(self, deadline: float, timeout: float) -> Frame:
        while True:
            grabbed = retrieve(self._camera, _ms(deadline - time.monotonic()))
            if grabbed is None:
                raise DeviceTimeout(self.name, "grab", f"no triggered frame within {timeout:g} s")
            index = self._count(grabbed)
            if grabbed.succeeded:
                return self._frame(grabbed, index, grabbed.arrived - self._exposure)
            self._lost += 1  # its index stays a gap: the plan takes that point again

    def _discard_late(self) -> None:
        """Drop frames still queued from grabs that gave up (a late frame), counting them."""
        while (grabbed := retrieve(self._camera, 0)) is not None:
            self._count(grabbed)
            self._late += 1

    def _count(self, grabbed: Grabbed) -> int:
        """The frame's index: its number in the session, plus (software trigger) the frames before it."""
        number = self._counter.advance(grabbed.block_id)
        self._since_connect = self._base + self._counter.expected
        return number if self._trigger is TriggerMode.HARDWARE else self._base + number

    def _frame(self, grabbed: Grabbed, index: int, host_start: float) -> Frame:
        fmt, raw = self._format, grabbed.raw
        assert fmt is not None
        assert raw is not None
        image = to_rgb(raw, fmt)
        if image.shape != self.shape:
            raise DeviceError(self.name, "grab", f"frame of shape {image.shape}, expected {self.shape}")
        if grabbed.ticks:  # the camera's clock
            timestamp, source = grabbed.ticks / self._tick_hz, "camera"
        else:  # none (pylon's emulator): the host's, at the trigger or the arrival less the exposure
            timestamp, source = host_start - self._t0, "host"
        meta = FrameMetadata(
            index=index,
            timestamp=timestamp,
            exposure=self._exposure,
            gain=self._gain,
            saturated_fraction=saturated_fraction(raw, fmt),
            trigger=self._trigger,
            extra={"block_id": grabbed.block_id, "timestamp_source": source, "pixel_format": fmt.name},
        )
        return Frame(image=image, meta=meta)

    # -- plumbing ---------------------------------------------------------------------------------------

    def _require(self, operation: str) -> None:
        if self._camera is None:
            raise DeviceDisconnected(self.name, operation, "not connected")
        if self._camera.IsCameraDeviceRemoved():
            self._lost_camera(operation)

    def _lost_camera(self, operation: str) -> None:
        self._removed += 1
        self.close()
        raise DeviceDisconnected(
            self.name,
            operation,
            "the camera was removed (unplugged, or its link or power lost); connect again",
        )

    @contextlib.contextmanager
    def _device_errors(self, operation: str) -> Iterator[None]:
        """``nodes.pylon_errors``, except that any failure on a camera that pylon reports removed is
        ``DeviceDisconnected`` (and the camera is released)."""
        try:
            with nodes.pylon_errors(self.name, operation):
                yield
        except DeviceError as exc:
            camera = self._camera
            if camera is not None and camera.IsCameraDeviceRemoved():
                try:
                    self._lost_camera(operation)
                except DeviceDisconnected as lost:
                    raise lost from exc
            raise
