"""The command-line options that choose the instrument and set its plugins' options (scan, calibrate).

One instrument plugin (``--instrument NAME``, default the virtual stage) takes ``--option KEY=VALUE``.
Where a command allows it (``scan``), ``--galvo``, ``--camera`` and ``--laser`` choose one plugin each,
as the window's device chooser does, and each option names the device it is for:
``--option camera.pixel_format=Mono12``.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from typing import Any

from dualstage.instrument.instrument import Instrument
from dualstage.instrument.plugin import PluginKind
from dualstage.instrument.registry import PluginRegistry

#: The devices an instrument is built from, in the order the options are given.
DEVICE_ROLES = ("galvo", "camera", "laser")

DEFAULT_INSTRUMENT = "virtual-stage"


def add_instrument_arguments(parser: argparse.ArgumentParser, *, devices: bool = False) -> None:
    """``--instrument``, ``--scene``, ``--seed`` and ``--option KEY=VALUE``; with ``devices``, also
    ``--galvo``, ``--camera`` and ``--laser``."""
    if devices:
        parser.add_argument(
            "--instrument",
            help=f"instrument plugin (default {DEFAULT_INSTRUMENT}, or give --galvo, --camera and --laser)",
        )
        for role in DEVICE_ROLES:
            others = " and ".join(f"--{other}" for other in DEVICE_ROLES if other != role)
            parser.add_argument(f"--{role}", metavar="PLUGIN", help=f"{role} plugin (with {others})")
    else:
        parser.add_argument(
            "--instrument",
            default=DEFAULT_INSTRUMENT,
            help=f"instrument plugin (default {DEFAULT_INSTRUMENT})",
        )
    parser.add_argument("--scene", help="virtual stage: the scene")
    parser.add_argument("--seed", type=int, help="virtual stage: the noise seed")
    parser.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="plugin option (repeatable), VALUE parsed as JSON when it can be; with --galvo, --camera and "
        "--laser, name the device: camera.exposure=0.001",
    )


@dataclass(frozen=True)
class InstrumentChoice:
    """One instrument plugin (``instrument``), or a galvo, camera and laser plugin (``devices``, by role),
    and the options of each plugin, by plugin name (as ``PluginRegistry.build_instrument`` takes them)."""

    instrument: str | None
    devices: dict[str, str] = field(default_factory=dict)
    options: dict[str, dict[str, Any]] = field(default_factory=dict)

    def build(self, registry: PluginRegistry) -> Instrument:
        """The instrument, not connected; ``PluginError`` for a plugin missing, broken or of another kind."""
        if self.instrument is not None:
            return registry.build_instrument(self.instrument, options=self.options)
        for role, name in self.devices.items():  # every plugin found before any option is checked
            registry.spec(name, PluginKind(role))
        return registry.build_instrument(**self.devices, options=self.options)

    @property
    def instrument_options(self) -> dict[str, Any]:
        """The instrument plugin's options (empty for one built from devices)."""
        return self.options.get(self.instrument, {}) if self.instrument is not None else {}


def _value(key: str, text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        if text.lstrip().startswith(("{", "[")):  # meant as JSON: a plain word is a string value
            reason = f"{exc.msg} at character {exc.pos}"
            raise ValueError(f"--option {key}: not valid JSON ({reason})") from None
        return text


def option_pairs(args: argparse.Namespace) -> list[tuple[str, Any]]:
    """Each ``--option KEY=VALUE`` as ``(KEY, value)``: JSON where it parses, else the text."""
    pairs = []
    for item in args.option:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--option: expected KEY=VALUE, got {item!r}")
        pairs.append((key, _value(key, value)))
    return pairs


def instrument_options(args: argparse.Namespace) -> dict[str, Any]:
    """The instrument plugin's options the arguments give; ``ValueError`` for a malformed ``--option``."""
    options = dict(option_pairs(args))
    if args.scene is not None:
        options["scene"] = args.scene
    if args.seed is not None:
        options["seed"] = args.seed
    return options


def instrument_choice(args: argparse.Namespace) -> InstrumentChoice:
    """What the arguments choose (``add_instrument_arguments`` with ``devices``); ``ValueError`` in one line
    for a mix of ``--instrument`` and device plugins, a device plugin missing, or an option for no device."""
    devices = {role: getattr(args, role) for role in DEVICE_ROLES if getattr(args, role, None)}
    if not devices:
        name = args.instrument or DEFAULT_INSTRUMENT
        return InstrumentChoice(instrument=name, options={name: instrument_options(args)})
    given = ", ".join(f"--{role}" for role in devices)
    if args.instrument is not None:
        raise ValueError(
            f"--instrument: give one instrument plugin or a galvo, camera and laser plugin, not both "
            f"(--instrument {args.instrument} with {given})"
        )
    missing = [f"--{role}" for role in DEVICE_ROLES if role not in devices]
    if missing:
        raise ValueError(
            f"{given}: an instrument built from device plugins needs all three: give {' and '.join(missing)} "
            "too (or one instrument plugin with --instrument)"
        )
    for flag in ("scene", "seed"):
        if getattr(args, flag) is not None:
            raise ValueError(
                f"--{flag}: an option of the virtual stage, not of --galvo, --camera and --laser"
            )
    options: dict[str, dict[str, Any]] = {name: {} for name in devices.values()}
    for key, value in option_pairs(args):
        role, dot, name = key.partition(".")
        if not dot or role not in devices or not name:
            raise ValueError(
                f"--option {key}: with --galvo, --camera and --laser, name the device the option is for: "
                f"galvo.{name or key}=..., camera.{name or key}=... or laser.{name or key}=..."
            )
        options[devices[role]][name] = value
    return InstrumentChoice(instrument=None, devices=devices, options=options)
