"""The instrument the operator has chosen and connected (Qt-free; its calls run in a device worker thread).

``InstrumentChoice`` names the plugins (one instrument plugin, or a galvo, a camera and a laser plugin)
and their options; it is what the settings remember between runs. ``DeviceSession`` builds the instrument
from the registry, connects and disconnects it, and does the operator's one-off device actions (exposure,
gain, laser, jog, a live frame). Every method that talks to a device may wait on it: the GUI calls them
through its device queue (``qt_tasks.QtTaskQueue``), never on its own thread.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from dualstage.instrument.calibration import Calibration
from dualstage.instrument.devices import Frame
from dualstage.instrument.instrument import Instrument
from dualstage.instrument.registry import PluginRegistry
from dualstage.instrument.scan_setup import default_calibration


class DeviceState(StrEnum):
    """What the status indicators show for each device."""

    DISCONNECTED = "disconnected"
    CONNECTING = "connecting"
    CONNECTED = "connected"
    SCANNING = "scanning"
    FAILED = "failed"


@dataclass(frozen=True)
class InstrumentChoice:
    """Plugins by name: ``instrument`` (a whole rig, e.g. the virtual stage) or ``galvo``, ``camera`` and
    ``laser``; ``options`` maps a plugin name to its options (as ``dualstage scan --option``)."""

    instrument: str | None = "virtual-stage"
    galvo: str | None = None
    camera: str | None = None
    laser: str | None = None
    options: dict[str, dict[str, Any]] = field(default_factory=dict)

    def plugin_names(self) -> list[str]:
        if self.instrument is not None:
            return [self.instrument]
        return [name for name in (self.galvo, self.camera, self.laser) if name]

    def describe(self) -> str:
        if self.instrument is not None:
            return self.instrument
        return f"galvo {self.galvo}, camera {self.camera}, laser {self.laser}"

    def to_settings(self) -> dict[str, Any]:
        return {
            "instrument": self.instrument,
            "galvo": self.galvo,
            "camera": self.camera,
            "laser": self.laser,
            "options": self.options,
        }

    @classmethod
    def from_recorded(cls, plugins: dict[str, dict[str, Any]]) -> InstrumentChoice:
        """The choice a dataset records (``scan_setup.recorded_plugins``)."""
        options = {entry["name"]: dict(entry["options"]) for entry in plugins.values() if entry["options"]}
        if "instrument" in plugins:
            return cls(instrument=plugins["instrument"]["name"], options=options)
        names = {kind: plugins[kind]["name"] for kind in ("galvo", "camera", "laser")}
        return cls(instrument=None, **names, options=options)

    @classmethod
    def from_settings(cls, data: Any) -> InstrumentChoice:
        """The choice remembered in the settings; the default (the virtual stage) if it is not usable."""
        if not isinstance(data, dict):
            return cls()
        options = data.get("options")
        if not isinstance(options, dict):
            options = {}
        names = {
            key: data.get(key) if isinstance(data.get(key), str) else None
            for key in ("instrument", "galvo", "camera", "laser")
        }
        if names["instrument"] is None and not all(names[k] for k in ("galvo", "camera", "laser")):
            return cls()
        return cls(**names, options={k: dict(v) for k, v in options.items() if isinstance(v, dict)})


@dataclass(frozen=True)
class ConnectedInstrument:
    """A connected instrument and what the GUI needs to know of it (read once, in the worker)."""

    choice: InstrumentChoice
    instrument: Instrument
    shape: tuple[int, int, int]
    bit_depth: int
    saturation_dn: float
    builtin_calibration: Calibration | None


class DeviceSession:
    """See the module docstring; ``registry`` is read once at start-up, as ``dualstage plugins`` reads it."""

    def __init__(self, registry: PluginRegistry) -> None:
        self.registry = registry
        self.connected: ConnectedInstrument | None = None
        self._lock = threading.Lock()  # guards ``connected`` between the worker and the GUI's reads

    # --- worker thread ----------------------------------------------------------------------------
    def connect(self, choice: InstrumentChoice) -> ConnectedInstrument:
        """Build the instrument from its plugins and connect it (closing any previous one)."""
        self.disconnect()
        if choice.instrument is not None:
            instrument = self.registry.build_instrument(choice.instrument, options=choice.options)
        else:
            instrument = self.registry.build_instrument(
                galvo=choice.galvo, camera=choice.camera, laser=choice.laser, options=choice.options
            )
        return self.adopt(choice, instrument)

    def adopt(self, choice: InstrumentChoice, instrument: Instrument) -> ConnectedInstrument:
        """Connect ``instrument`` (built elsewhere, e.g. for a resumed dataset) and make it the session's."""
        self.disconnect()
        instrument.connect()
        camera = instrument.camera
        builtin = None
        if choice.instrument is not None:
            try:
                builtin = default_calibration(self.registry, choice.instrument, instrument)
            except ValueError:
                builtin = None  # a real rig: the operator loads a calibration file
        saturation = camera.describe().get("saturation_dn", 2**camera.bit_depth - 1)
        connected = ConnectedInstrument(
            choice=choice,
            instrument=instrument,
            shape=camera.shape,
            bit_depth=camera.bit_depth,
            saturation_dn=float(saturation),
            builtin_calibration=builtin,
        )
        with self._lock:
            self.connected = connected
        return connected

    def disconnect(self) -> None:
        """Close the instrument (laser first); nothing if none is connected."""
        with self._lock:
            connected, self.connected = self.connected, None
        if connected is not None:
            connected.instrument.close()

    def _instrument(self) -> Instrument:
        with self._lock:
            if self.connected is None:
                raise RuntimeError("no instrument is connected: connect one in the instrument panel")
            return self.connected.instrument

    def set_exposure(self, seconds: float) -> float:
        return self._instrument().camera.set_exposure(seconds)

    def set_gain(self, gain: float) -> float:
        return self._instrument().camera.set_gain(gain)

    def set_laser(self, *, enabled: bool, power_w: float) -> tuple[bool, float, bool]:
        """Set power, then switch; returns (enabled, power W, interlock closed) as read back."""
        laser = self._instrument().laser
        laser.set_power(power_w)
        laser.set_enabled(enabled)
        return laser.enabled, laser.power, laser.interlock_closed()

    def move_galvo(self, x: int, y: int) -> tuple[int, int]:
        """Move and wait until settled; returns the read-back position (command units)."""
        galvo = self._instrument().galvo
        galvo.move(int(x), int(y))
        galvo.wait_settled()
        return galvo.position()

    def grab(self) -> Frame:
        """One frame at the camera's current settings (the live view)."""
        return self._instrument().camera.grab()

    def device_status(self) -> dict[str, Any]:
        """Read-back of the settings the panel shows."""
        instrument = self._instrument()
        return {
            "exposure": instrument.camera.exposure,
            "gain": instrument.camera.gain,
            "laser_enabled": instrument.laser.enabled,
            "laser_power": instrument.laser.power,
            "position": instrument.galvo.position(),
        }
