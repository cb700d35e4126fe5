"""Finds plugins through the entry-point group ``dualstage.plugins`` and builds devices from them.

Loading is lazy and forgiving: a plugin whose import fails, or whose entry point names something that is not
a ``PluginSpec``, is listed with the reason and never stops the application (``dualstage plugins`` and
the GUI show it). Our own plugins are registered in our pyproject exactly as a third party registers theirs.
"""

from __future__ import annotations

import traceback
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib import metadata
from typing import Any

from .devices import Camera, Galvo, Laser
from .instrument import Instrument
from .plugin import ENTRY_POINT_GROUP, PluginKind, PluginSpec

_KIND_PROTOCOLS: dict[PluginKind, type] = {
    PluginKind.GALVO: Galvo,
    PluginKind.CAMERA: Camera,
    PluginKind.LASER: Laser,
}


def _article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"


class PluginError(LookupError):
    """A plugin that is not installed, did not load, or is of the wrong kind."""


@dataclass(frozen=True)
class PluginInfo:
    """One entry point of the group, loaded or not.

    ``kind`` and ``version`` come from the spec when it loaded, else ``kind`` is None and ``version`` is the
    distribution's version; ``error`` is one line when ``loaded`` is False, ``details`` the traceback.
    """

    name: str
    target: str
    distribution: str | None
    loaded: bool
    kind: PluginKind | None
    version: str | None
    summary: str
    error: str | None = None
    details: str | None = None
    spec: PluginSpec | None = None


def _load(entry: metadata.EntryPoint) -> PluginInfo:
    dist = entry.dist
    dist_name = dist.metadata["Name"] if dist is not None else None
    dist_version = dist.version if dist is not None else None

    def failed(error: str, details: str | None = None) -> PluginInfo:
        return PluginInfo(
            name=entry.name,
            target=entry.value,
            distribution=dist_name,
            loaded=False,
            kind=None,
            version=dist_version,
            summary="",
            error=error,
            details=details,
        )

    try:
        obj = entry.load()
    except Exception as exc:  # a broken plugin must never stop the application
        return failed(f"import failed: {type(exc).__name__}: {exc}", traceback.format_exc())
    if not isinstance(obj, PluginSpec):
        return failed(f"{entry.value} is a {type(obj).__name__}, not a dualstage PluginSpec")
    return PluginInfo(
        name=entry.name,
        target=entry.value,
        distribution=dist_name,
        loaded=True,
        kind=obj.kind,
        version=obj.version,
        summary=obj.summary,
        spec=obj,
    )


def discover(group: str = ENTRY_POINT_GROUP) -> list[PluginInfo]:
    """Every entry point of ``group`` on the current ``sys.path``, by name, each loaded or with its error."""
    entries = sorted(metadata.entry_points(group=group), key=lambda e: (e.name, e.value))
    return [_load(entry) for entry in entries]


class PluginRegistry:
    """The plugins found at start-up; builds devices and instruments by plugin name."""

    def __init__(self, plugins: Iterable[PluginInfo] | None = None) -> None:
        self.plugins: list[PluginInfo] = list(discover() if plugins is None else plugins)

    def names(self, kind: PluginKind | None = None) -> list[str]:
        """Names of the plugins that loaded, of one kind if given."""
        return [p.name for p in self.plugins if p.loaded and (kind is None or p.kind is kind)]

    def info(self, name: str) -> PluginInfo:
        for plugin in self.plugins:
            if plugin.name == name:
                return plugin
        available = ", ".join(self.names()) or "none"
        raise PluginError(f"plugin {name!r} is not installed (loaded plugins: {available})")

    def spec(self, name: str, kind: PluginKind) -> PluginSpec:
        """The loaded spec of ``name``; ``PluginError`` if missing, broken or not of ``kind``."""
        plugin = self.info(name)
        if not plugin.loaded or plugin.spec is None:
            raise PluginError(f"plugin {name!r} did not load: {plugin.error}")
        if plugin.kind is not kind:
            made = plugin.kind.value if plugin.kind else "?"
            wanted = kind.value
            raise PluginError(
                f"plugin {name!r} makes {_article(made)} {made}, not {_article(wanted)} {wanted}"
            )
        return plugin.spec

    def create_device(self, name: str, kind: PluginKind, options: Mapping[str, Any] | None = None) -> Any:
        """A galvo, camera or laser from plugin ``name``, checked against its Protocol."""
        spec = self.spec(name, kind)
        device = spec.create(dict(options or {}))
        protocol = _KIND_PROTOCOLS[kind]
        if not isinstance(device, protocol):
            raise PluginError(
                f"plugin {name!r} returned a {type(device).__name__}, which is not a {kind.value}"
            )
        return device

    def build_instrument(
        self,
        instrument: str | None = None,
        *,
        galvo: str | None = None,
        camera: str | None = None,
        laser: str | None = None,
        options: Mapping[str, Mapping[str, Any]] | None = None,
    ) -> Instrument:
        """An ``Instrument`` from one instrument plugin, or from one galvo, camera and laser plugin.

        ``options`` maps a plugin name to its options. With neither form given, the virtual stage.
        """
        opts = dict(options or {})
        if instrument is None and not (galvo or camera or laser):
            instrument = "virtual-stage"
        if instrument is not None:
            if galvo or camera or laser:
                raise PluginError("give either an instrument plugin or galvo/camera/laser plugins, not both")
            spec = self.spec(instrument, PluginKind.INSTRUMENT)
            built = spec.create(dict(opts.get(instrument, {})))
            if not isinstance(built, Instrument):
                raise PluginError(
                    f"plugin {instrument!r} returned a {type(built).__name__}, not an Instrument"
                )
            built.description.setdefault(
                "plugins", {"instrument": {"name": instrument, "version": spec.version}}
            )
            return built
        if not (galvo and camera and laser):
            raise PluginError("an instrument built from devices needs a galvo, a camera and a laser plugin")
        devices = {
            kind: self.create_device(name, kind, opts.get(name, {}))
            for kind, name in (
                (PluginKind.GALVO, galvo),
                (PluginKind.CAMERA, camera),
                (PluginKind.LASER, laser),
            )
        }
        return Instrument(
            galvo=devices[PluginKind.GALVO],
            camera=devices[PluginKind.CAMERA],
            laser=devices[PluginKind.LASER],
            description={
                "plugins": {
                    kind.value: {
                        "name": name,
                        "version": self.spec(name, kind).version,
                        "options": opts.get(name, {}),
                    }
                    for kind, name in (
                        (PluginKind.GALVO, galvo),
                        (PluginKind.CAMERA, camera),
                        (PluginKind.LASER, laser),
                    )
                }
            },
        )
