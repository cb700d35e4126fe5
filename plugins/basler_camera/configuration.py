"""What ``connect`` and ``set_trigger`` set on a Basler camera: format, region, black level, automatic
controls off, and the trigger (one exposure per software command or per pulse on an input line).

Each function takes an open ``pylon.InstantCamera`` that is not grabbing, sets what it is given, and
returns what the camera reads back; a value the camera refuses is ``CommandRefused`` naming the option.
"""

from __future__ import annotations

import math
from typing import Any

from dualstage.instrument.devices import TriggerMode
from dualstage.instrument.errors import CommandRefused
from dualstage.instrument.limits import CameraLimits

from . import nodes
from .pixel_formats import PixelFormat, camera_name, lookup, supported
from .settings import BaslerSettings, Edge, Roi

#: Exposure features, SFNC first; both in microseconds.
EXPOSURE_NODES = ("ExposureTime", "ExposureTimeAbs")
MICROSECOND = 1e-6


def apply_format(camera: Any, device: str, wanted: PixelFormat | None) -> PixelFormat:
    """Set ``wanted`` (None: keep the camera's) and return the format the camera now delivers."""
    node = nodes.feature(camera, "PixelFormat")
    offered = nodes.entries(node)
    if wanted is not None:
        name = camera_name(wanted, offered)
        if name is None:
            takes = ", ".join(supported(offered)) or "none this driver takes"
            raise CommandRefused(
                device,
                f"set pixel_format {wanted.name}",
                f"the camera does not offer it (it offers: {takes})",
            )
        nodes.write(device, node, name, what="pixel_format")
    current = str(nodes.read(node))
    found = lookup(current)
    if found is None:
        takes = ", ".join(supported(offered)) or "none"
        raise CommandRefused(
            device,
            "connect",
            f"the camera delivers {current}, which this driver does not take: give the option pixel_format "
            f"(the camera offers: {takes})",
        )
    return found


def apply_roi(camera: Any, device: str, roi: Roi) -> tuple[int, int]:
    """Set the region (offsets to 0 first, so that a larger size fits) and return (height, width)."""
    given = {"Width": roi.width, "Height": roi.height, "OffsetX": roi.offset_x, "OffsetY": roi.offset_y}
    options = {"Width": "width", "Height": "height", "OffsetX": "offset_x", "OffsetY": "offset_y"}
    if roi.width is not None or roi.height is not None:
        for offset in ("OffsetX", "OffsetY"):
            node = nodes.feature(camera, offset)
            if node is not None and nodes.writable(node):
                node.SetValue(int(node.GetMin()))
    for name in ("Width", "Height", "OffsetX", "OffsetY"):
        value = given[name]
        if value is None:
            continue
        node = nodes.feature(camera, name)
        if node is None:
            raise CommandRefused(device, f"set {options[name]} {value}", f"the camera has no {name}")
        low, high, step = int(node.GetMin()), int(node.GetMax()), int(node.GetInc())
        if not low <= value <= high or (value - low) % step:
            steps = f" in steps of {step}" if step > 1 else ""
            raise CommandRefused(
                device, f"set {options[name]} {value}", f"the camera takes {low} to {high}{steps} now"
            )
        nodes.write(device, node, value, what=options[name])
    height = nodes.read(nodes.feature(camera, "Height"))
    width = nodes.read(nodes.feature(camera, "Width"))
    return int(height), int(width)


def apply_black_level(camera: Any, device: str, level: float | None) -> float | None:
    """Set the black level if given; the camera's value (None if it has none)."""
    node = nodes.first_of(camera, ("BlackLevel", "BlackLevelRaw"))
    if level is not None:
        if node is None:
            raise CommandRefused(device, f"set black_level {level:g}", "the camera has no black level")
        nodes.write(device, node, type(node.GetValue())(level), what="black_level")
    value = nodes.read(node)
    return None if value is None else float(value)


def exposure_range(camera: Any, device: str) -> tuple[Any, float, float]:
    """The exposure node and its range in seconds, with automatic exposure switched off."""
    nodes.set_if_writable(nodes.feature(camera, "ExposureAuto"), "Off")
    nodes.set_if_writable(nodes.feature(camera, "ExposureMode"), "Timed")
    node = nodes.first_of(camera, EXPOSURE_NODES)
    if node is None:
        raise CommandRefused(device, "connect", f"the camera has none of {', '.join(EXPOSURE_NODES)}")
    low, high = nodes.float_range(node)
    return node, low * MICROSECOND, high * MICROSECOND


def gain_range(camera: Any) -> tuple[Any | None, float, float]:
    """The gain node (dB; None where the camera has only a raw gain of its own unit) and its range as
    multipliers, with automatic gain switched off. Without a dB gain the range is [1, 1]."""
    nodes.set_if_writable(nodes.feature(camera, "GainAuto"), "Off")
    node = nodes.feature(camera, "Gain")
    if node is None:
        return None, 1.0, 1.0
    low, high = nodes.float_range(node)
    return node, from_db(low), from_db(high)


def limits(camera: Any, device: str) -> CameraLimits:
    """The camera's exposure (seconds) and gain (multiplier) ranges, from its node map."""
    _, exposure_min, exposure_max = exposure_range(camera, device)
    _, gain_min, gain_max = gain_range(camera)
    return CameraLimits(exposure_min, exposure_max, gain_min, gain_max)


def to_db(gain: float) -> float:
    """A gain multiplier in dB (amplitude: 20 log10)."""
    return 20.0 * math.log10(gain)


def from_db(db: float) -> float:
    return float(10.0 ** (db / 20.0))


def apply_trigger(camera: Any, device: str, mode: TriggerMode, settings: BaslerSettings) -> None:
    """One exposure per trigger: ``FrameStart`` on, from ``Software`` or the configured input line and
    edge; the free-running frame-rate limit off, so that the trigger alone sets the pace."""
    operation = f"set trigger {mode.value}"
    selector = nodes.required(camera, "TriggerSelector", device, operation)
    if "FrameStart" not in nodes.entries(selector):
        raise CommandRefused(device, operation, "the camera has no FrameStart trigger")
    with nodes.pylon_errors(device, operation):
        selector.SetValue("FrameStart")
        source = nodes.required(camera, "TriggerSource", device, operation)
        sources = nodes.entries(source)
        wanted = "Software" if mode is TriggerMode.SOFTWARE else settings.trigger_line
        if wanted not in sources:
            option = "" if mode is TriggerMode.SOFTWARE else " (option trigger_line)"
            lines = ", ".join(s for s in sources if s.startswith("Line")) or "none"
            raise CommandRefused(
                device, operation, f"the camera has no trigger source {wanted}{option}; its lines: {lines}"
            )
        if mode is TriggerMode.HARDWARE:
            line = nodes.feature(camera, "LineSelector")
            if line is not None and wanted in nodes.entries(line):
                line.SetValue(wanted)
                nodes.set_if_writable(nodes.feature(camera, "LineMode"), "Input")  # a GPIO line
        nodes.required(camera, "TriggerMode", device, operation).SetValue("On")
        source.SetValue(wanted)
        if mode is TriggerMode.HARDWARE:
            activation = nodes.feature(camera, "TriggerActivation")
            edge: Edge = settings.trigger_edge
            if activation is not None:
                activation.SetValue(edge.activation)
        enable = nodes.feature(camera, "AcquisitionFrameRateEnable")
        if enable is not None and nodes.writable(enable):
            enable.SetValue(False)
