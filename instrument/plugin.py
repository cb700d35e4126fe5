"""What a plugin declares: its name, the kind of thing it makes, its version, and a factory.

A plugin is a ``PluginSpec`` object named by an entry point in the group ``dualstage.plugins``::

    [project.entry-points."dualstage.plugins"]
    my-galvo = "my_package.galvo:PLUGIN"

``create(options)`` takes a mapping of option names to values (from a TOML table or the command line's
``--option key=value``) and returns a ``Galvo``, ``Camera`` or ``Laser``, or for ``kind = INSTRUMENT`` a whole
``Instrument`` (the virtual stage: three devices sharing one simulated bench). See docs/plugins.md.

Each option is declared with a one-line description, as plain text or as an ``OptionSpec`` that adds its
default and the values it allows; ``option_specs`` reads either, so listings and the GUI's chooser show
defaults and offer the choices, and ``OptionSpec.problem`` checks a value before a device is built.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from importlib import metadata
from typing import Any

#: The entry-point group dualstage searches.
ENTRY_POINT_GROUP = "dualstage.plugins"


class PluginKind(StrEnum):
    """What a plugin's factory returns."""

    INSTRUMENT = "instrument"
    GALVO = "galvo"
    CAMERA = "camera"
    LASER = "laser"


@dataclass(frozen=True)
class OptionSpec:
    """One option a plugin's factory takes.

    Attributes
    ----------
    description : str
        One line: what the option does, with its unit.
    default : object, optional
        The value the factory uses when the option is not given (None: no default, or one that depends on
        something else, which the description says). Its type is the option's: a bool, an int, a float or a
        string; a value given for an option with an int default must be an integer, and so on.
    choices : tuple
        The only values allowed (empty: any value of the option's type).
    """

    description: str
    default: Any = None
    choices: tuple[Any, ...] = ()

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is not allowed (a sentence without the option's name), or None. Text that a
        number option would parse (``"12"`` from ``--option seed=12``) is allowed: factories accept text."""
        if self.choices:
            if value in self.choices or str(value) in map(_text, self.choices):
                return None
            return f"must be one of {', '.join(map(_text, self.choices))}, not {_text(value)}"
        if isinstance(self.default, bool):
            if isinstance(value, bool) or str(value).lower() in ("true", "false"):
                return None
            return f"must be true or false, not {_text(value)}"
        if isinstance(self.default, int):
            number = _number(value)
            if number is None or not number.is_integer():
                return f"must be an integer, not {_text(value)}"
        elif isinstance(self.default, float) and _number(value) is None:
            return f"must be a number, not {_text(value)}"
        return None


def _number(value: Any) -> float | None:
    """``value`` (a number or its text) as a finite float, or None."""
    if isinstance(value, bool):
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def _text(value: Any) -> str:
    """``value`` as it is typed: ``true``, ``12``, ``glossy-sphere``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def option_specs(options: Mapping[str, str | OptionSpec]) -> dict[str, OptionSpec]:
    """Every option of a declaration as an ``OptionSpec`` (a plain description: no default, any value)."""
    return {
        name: spec if isinstance(spec, OptionSpec) else OptionSpec(str(spec))
        for name, spec in options.items()
    }


@dataclass(frozen=True)
class PluginSpec:
    """A plugin's declaration.

    Attributes
    ----------
    name : str
        Short name, as the entry point names it (``virtual-stage``).
    kind : PluginKind
        What ``create`` returns.
    version : str
        The plugin's version (usually its package's).
    summary : str
        One line for ``dualstage plugins`` and the GUI's device chooser.
    create : callable
        ``create(options) -> device or Instrument``; raises ``ValueError`` naming a bad option.
    options : Mapping[str, str | OptionSpec]
        Option names the factory accepts, each with a one-line description or an ``OptionSpec`` (the
        description, the default, the allowed values), shown in listings and the device chooser.
    extras : Mapping[str, callable]
        Optional services, by name. An instrument plugin may offer ``"calibration"``:
        ``calibration(instrument) -> dict`` (a calibration file's contents, for a simulator: its truth)
        and ``"truth"``: ``truth(description) -> renderer`` (ground truth of a simulated dataset).
    """

    name: str
    kind: PluginKind
    version: str
    summary: str
    create: Callable[[Mapping[str, Any]], Any]
    options: Mapping[str, str | OptionSpec] = field(default_factory=dict)
    extras: Mapping[str, Callable[..., Any]] = field(default_factory=dict)

    @property
    def option_specs(self) -> dict[str, OptionSpec]:
        """``options`` with every entry an ``OptionSpec``."""
        return option_specs(self.options)


def check_options(plugin: str, options: Mapping[str, Any], allowed: Mapping[str, object]) -> None:
    """Raise ``ValueError`` naming any option ``plugin`` does not take (typos must not pass silently)."""
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        known = ", ".join(sorted(allowed)) or "none"
        raise ValueError(f"plugin {plugin}: unknown option {', '.join(unknown)} (it takes: {known})")


def package_version(distribution: str = "dualstage") -> str:
    """The installed version of ``distribution``; ``0+unknown`` in a source tree that was never installed."""
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return "0+unknown"
