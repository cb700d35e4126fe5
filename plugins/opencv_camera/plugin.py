"""The ``opencv-camera`` plugin: a camera, stream or video file through OpenCV (``driver.OpenCVCamera``).

Options arrive from a TOML table (typed values) or the command line's ``--option key=value`` (strings), so
each is accepted either way and checked here, with a ``ValueError`` that names the option.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

from dualstage.instrument.plugin import OptionSpec, PluginKind, PluginSpec, check_options, package_version

from .driver import OpenCVCamera

NAME = "opencv-camera"

OPTIONS: Mapping[str, str | OptionSpec] = {
    # the default as text: a source may be a number or a URL, so the type is not checked before connecting
    "source": OptionSpec("camera index (0 = the first camera), stream URL, or video file", default="0"),
    "exposure": "seconds: set on a camera at connect; for a video file, the exposure it was recorded with "
    "(default: the camera's setting, or the file's frame period)",
    "gain": "set on a camera at connect, in the backend's CAP_PROP_GAIN units; for a video file, the gain it "
    "was recorded with (default: the camera's setting, or 1)",
}


def _source(value: Any) -> int | str:
    if isinstance(value, bool):
        raise ValueError(f"plugin {NAME}: option source must be a camera index, URL or file, got {value!r}")
    if isinstance(value, int):
        if value < 0:
            raise ValueError(f"plugin {NAME}: option source: a camera index is 0 or more, got {value}")
        return value
    if isinstance(value, str | os.PathLike):
        text = os.fspath(value).strip()
        if not text:
            raise ValueError(f"plugin {NAME}: option source is empty")
        return int(text) if text.isdigit() else text
    raise ValueError(f"plugin {NAME}: option source must be a camera index, URL or file, got {value!r}")


def _number(options: Mapping[str, Any], key: str, *, positive: bool) -> float | None:
    if key not in options:
        return None
    value = options[key]
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if isinstance(value, bool) or not math.isfinite(number) or number < 0 or (positive and number == 0):
        expected = "a positive number of seconds" if positive else "a number, 0 or more"
        raise ValueError(f"plugin {NAME}: option {key} must be {expected}, got {value!r}")
    return number


def create(options: Mapping[str, Any]) -> OpenCVCamera:
    """An unconnected ``OpenCVCamera`` from the plugin's options."""
    check_options(NAME, options, OPTIONS)
    return OpenCVCamera(
        _source(options.get("source", 0)),
        exposure=_number(options, "exposure", positive=True),
        gain=_number(options, "gain", positive=False),
    )


PLUGIN = PluginSpec(
    name=NAME,
    kind=PluginKind.CAMERA,
    version=package_version(),
    summary="a camera by index, a stream URL or a video file, through OpenCV (software trigger)",
    create=create,
    options=OPTIONS,
)
