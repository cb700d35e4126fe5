"""The ``serial-galvo`` and ``serial-laser`` plugins: the galvo and the laser of one serial controller.

Give both the same ``port``: they share one connection. Option values may be text (``--option baudrate=9600``)
or numbers (a TOML table); ``create`` checks them and raises ``ValueError`` naming the bad option. Creating a
device opens nothing: the instrument connects it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from dualstage.instrument.devices import DEFAULT_TIMEOUT, Galvo, Laser
from dualstage.instrument.limits import COMMAND_MAX, COMMAND_MIN, GalvoLimits
from dualstage.instrument.plugin import OptionSpec, PluginKind, PluginSpec, check_options, package_version

from .connection import DEFAULT_BAUDRATE
from .galvo import SerialGalvo
from .laser import SerialLaser

_COMMON: dict[str, str | OptionSpec] = {
    "port": "serial device of the controller (/dev/ttyUSB0, /dev/serial/by-id/..., COM3) or a pyserial URL; "
    "required",
    "baudrate": OptionSpec(
        "line speed, baud; the same for the galvo and the laser", default=DEFAULT_BAUDRATE
    ),
    "timeout": OptionSpec(
        "seconds a call waits for the controller when given none", default=float(DEFAULT_TIMEOUT)
    ),
}
GALVO_OPTIONS: dict[str, str | OptionSpec] = {
    **_COMMON,
    **{
        f"{axis}_{end}": OptionSpec(
            "soft limit, command units", default=COMMAND_MIN if end == "min" else COMMAND_MAX
        )
        for axis in ("x", "y")
        for end in ("min", "max")
    },
}
LASER_OPTIONS: dict[str, str | OptionSpec] = {
    **_COMMON,
    "max_power": "highest power allowed, W (default: the controller's maximum)",
}


def _text_port(plugin: str, options: Mapping[str, Any]) -> str:
    port = options.get("port")
    if not isinstance(port, str) or not port.strip():
        raise ValueError(f"plugin {plugin}: option port is required (the controller's serial device)")
    return port.strip()


def _integer(plugin: str, options: Mapping[str, Any], name: str, default: int, *, low: int, high: int) -> int:
    value = options.get(name, default)
    try:
        if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
            raise ValueError
        number = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"plugin {plugin}: option {name} must be an integer, not {value!r}") from None
    if not low <= number <= high:
        raise ValueError(f"plugin {plugin}: option {name} must be in [{low}, {high}], not {number}")
    return number


def _positive(plugin: str, options: Mapping[str, Any], name: str, default: float | None) -> float | None:
    value = options.get(name, default)
    if value is None:
        return None
    try:
        if isinstance(value, bool):
            raise ValueError
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"plugin {plugin}: option {name} must be a number, not {value!r}") from None
    if not math.isfinite(number) or number <= 0:
        raise ValueError(f"plugin {plugin}: option {name} must be a positive number of seconds or watts")
    return number


def _common(plugin: str, options: Mapping[str, Any], allowed: Mapping[str, object]) -> tuple[str, int, float]:
    check_options(plugin, options, allowed)
    port = _text_port(plugin, options)
    baudrate = _integer(plugin, options, "baudrate", DEFAULT_BAUDRATE, low=50, high=20_000_000)
    timeout = _positive(plugin, options, "timeout", DEFAULT_TIMEOUT)
    assert timeout is not None
    return port, baudrate, timeout


def create_galvo(options: Mapping[str, Any]) -> Galvo:
    """A ``SerialGalvo`` from plugin options (not connected)."""
    port, baudrate, timeout = _common("serial-galvo", options, GALVO_OPTIONS)
    bounds = {
        name: _integer("serial-galvo", options, name, default, low=COMMAND_MIN, high=COMMAND_MAX)
        for name, default in (
            ("x_min", COMMAND_MIN),
            ("x_max", COMMAND_MAX),
            ("y_min", COMMAND_MIN),
            ("y_max", COMMAND_MAX),
        )
    }
    try:
        limits = GalvoLimits(**bounds)
    except ValueError as exc:
        raise ValueError(f"plugin serial-galvo: options x_min..y_max: {exc}") from None
    return SerialGalvo(port, baudrate=baudrate, timeout=timeout, limits=limits)


def create_laser(options: Mapping[str, Any]) -> Laser:
    """A ``SerialLaser`` from plugin options (not connected)."""
    port, baudrate, timeout = _common("serial-laser", options, LASER_OPTIONS)
    max_power = _positive("serial-laser", options, "max_power", None)
    return SerialLaser(port, baudrate=baudrate, timeout=timeout, max_power=max_power)


GALVO_PLUGIN = PluginSpec(
    name="serial-galvo",
    kind=PluginKind.GALVO,
    version=package_version(),
    summary="2-axis galvo on a serial controller (hardware-timed waveforms, camera trigger output)",
    create=create_galvo,
    options=GALVO_OPTIONS,
)

LASER_PLUGIN = PluginSpec(
    name="serial-laser",
    kind=PluginKind.LASER,
    version=package_version(),
    summary="laser output of the serial galvo controller (power, emission, interlock)",
    create=create_laser,
    options=LASER_OPTIONS,
)
