"""What a plugin declares: its name, the kind of thing it makes, its version, and a factory.

A plugin is a ``PluginSpec`` object named by an entry point in the group ``dualstage.plugins``::

    [project.entry-points."dualstage.plugins"]
    my-galvo = "my_package.galvo:PLUGIN"

``create(options)`` takes a mapping of option names to values (from a TOML table or the command line's
``--option key=value``) and returns a ``Galvo``, ``Camera`` or ``Laser``, or for ``kind = INSTRUMENT`` a whole
``Instrument`` (the virtual stage: three devices sharing one simulated bench). See docs/plugins.md.
"""

from __future__ import annotations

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
    options : Mapping[str, str]
        Option names the factory accepts, each with a one-line description (shown in listings).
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
    options: Mapping[str, str] = field(default_factory=dict)
    extras: Mapping[str, Callable[..., Any]] = field(default_factory=dict)


def check_options(plugin: str, options: Mapping[str, Any], allowed: Mapping[str, str]) -> None:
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
