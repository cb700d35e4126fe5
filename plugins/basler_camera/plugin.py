"""The ``basler-camera`` plugin's declaration: its options, checked into ``BaslerSettings``.

Options arrive from a TOML table (typed values) or the command line's ``--option key=value`` (text), so each
is accepted either way and checked here, with a ``ValueError`` that names the option. Creating the camera
opens nothing: the instrument connects it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from dualstage.instrument.plugin import OptionSpec, PluginKind, PluginSpec, check_options, package_version

from .discovery import Selector
from .driver import BaslerCamera
from .pixel_formats import FORMATS, PixelFormat
from .settings import DEFAULT_BUFFERS, BaslerSettings, Edge, Roi

NAME = "basler-camera"

#: The input lines a Basler camera's trigger can come from (ace: Line1 opto-isolated in, Line3/Line4 GPIO).
TRIGGER_LINES = ("Line1", "Line2", "Line3", "Line4")

OPTIONS: Mapping[str, str | OptionSpec] = {
    "serial": "the camera's serial number (its label, or pylon Viewer); default: by user_name or index",
    "user_name": "the camera's user-defined name (DeviceUserID, set in pylon Viewer)",
    "index": OptionSpec("the camera's place in pylon's list, 0 = the first (without serial or user_name)", 0),
    "pixel_format": OptionSpec(
        "pixel format: mono, RGB/BGR, or raw Bayer (demosaiced here); default: the camera's current one",
        choices=tuple(FORMATS),
    ),
    "width": "pixels read out across; default: the camera's current width",
    "height": "pixels read out down; default: the camera's current height",
    "offset_x": "first column read out, pixels; default: the camera's current offset",
    "offset_y": "first row read out, pixels; default: the camera's current offset",
    "exposure": "seconds, set at connect; default: the camera's current exposure",
    "gain": "multiplier of the base sensitivity (1 = 0 dB), set at connect; default: the camera's gain",
    "black_level": "the camera's BlackLevel (DN on most models), set at connect; default: the camera's",
    "trigger_line": OptionSpec(
        "input line wired to the galvo controller's trigger output (hardware trigger)", "Line1", TRIGGER_LINES
    ),
    "trigger_edge": OptionSpec(
        "edge of the trigger pulse that starts an exposure", Edge.RISING.value, tuple(e.value for e in Edge)
    ),
    "buffers": OptionSpec("frame buffers pylon keeps in flight (MaxNumBuffer), 2 to 1024", DEFAULT_BUFFERS),
}


def _bad(key: str, expected: str, value: Any) -> ValueError:
    return ValueError(f"plugin {NAME}: option {key} must be {expected}, got {value!r}")


def _text(options: Mapping[str, Any], key: str) -> str | None:
    if key not in options:
        return None
    value = options[key]
    if isinstance(value, bool) or not isinstance(value, str | int) or not str(value).strip():
        raise _bad(key, "a non-empty text", value)
    return str(value).strip()


def _integer(options: Mapping[str, Any], key: str, *, low: int, high: int = 1 << 20) -> int | None:
    if key not in options:
        return None
    value = options[key]
    try:
        if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
            raise ValueError
        number = int(value)
    except (TypeError, ValueError):
        raise _bad(key, "an integer", value) from None
    if not low <= number <= high:
        raise _bad(key, f"an integer from {low} to {high}", value)
    return number


def _number(options: Mapping[str, Any], key: str, *, positive: bool) -> float | None:
    if key not in options:
        return None
    value = options[key]
    try:
        number = math.nan if isinstance(value, bool) else float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not math.isfinite(number) or number < 0 or (positive and number == 0):
        raise _bad(key, "a positive number" if positive else "a number, 0 or more", value)
    return number


def _choice(options: Mapping[str, Any], key: str, choices: tuple[str, ...], default: str) -> str:
    value = options.get(key, default)
    if value not in choices:
        raise _bad(key, f"one of {', '.join(choices)}", value)
    return str(value)


def settings_from_options(options: Mapping[str, Any]) -> BaslerSettings:
    """The settings the options give; ``ValueError`` naming the first bad option."""
    check_options(NAME, options, OPTIONS)
    try:
        selector = Selector(
            serial=_text(options, "serial"),
            user_name=_text(options, "user_name"),
            index=_integer(options, "index", low=0) or 0,
        )
    except ValueError as exc:
        if str(exc).startswith(f"plugin {NAME}"):
            raise
        raise ValueError(f"plugin {NAME}: options serial, user_name: {exc}") from None
    fmt: PixelFormat | None = None
    if "pixel_format" in options:
        fmt = FORMATS[_choice(options, "pixel_format", tuple(FORMATS), "")]
    roi = Roi(
        width=_integer(options, "width", low=1),
        height=_integer(options, "height", low=1),
        offset_x=_integer(options, "offset_x", low=0),
        offset_y=_integer(options, "offset_y", low=0),
    )
    gain = _number(options, "gain", positive=True)
    return BaslerSettings(
        selector=selector,
        pixel_format=fmt,
        roi=roi,
        exposure=_number(options, "exposure", positive=True),
        gain=gain,
        black_level=_number(options, "black_level", positive=False),
        trigger_line=_choice(options, "trigger_line", TRIGGER_LINES, "Line1"),
        trigger_edge=Edge(_choice(options, "trigger_edge", tuple(e.value for e in Edge), Edge.RISING.value)),
        buffers=_integer(options, "buffers", low=2, high=1024) or DEFAULT_BUFFERS,
    )


def create(options: Mapping[str, Any]) -> BaslerCamera:
    """An unconnected ``BaslerCamera`` from the plugin's options."""
    return BaslerCamera(settings_from_options(options))


PLUGIN = PluginSpec(
    name=NAME,
    kind=PluginKind.CAMERA,
    version=package_version(),
    summary="a Basler camera through pylon (pypylon): 8-16 bit mono, colour or Bayer, hardware trigger",
    create=create,
    options=OPTIONS,
)
