"""The main window's persisted choices, typed, with their defaults: what a session starts from.

QSettings stores strings (and on some platforms native booleans); ``WindowSettings.read`` turns whatever
is stored under each key into a typed value, and falls back to the default for a key that is missing or
does not parse (a settings file from an older version must never stop the application from starting).
``values()`` is the same in the form a QSettings store takes. The keys are those the application has
always used, so existing settings carry over. Qt-free: the window gives it ``settings.value``.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: Where new datasets go when the operator has chosen no folder yet.
DEFAULT_SCAN_FOLDER = Path.home() / "dualstage-scans"


@dataclass(frozen=True)
class MonitorSettings:
    """How the monitors show their images; None keeps the view's own default."""

    false_colour: bool | None = None
    saturated: bool | None = None
    masks: bool | None = None
    grid: bool | None = None
    fisheye_scale: str | None = None
    progress_scale: str | None = None
    progress_mode: str | None = None

    @classmethod
    def from_options(cls, options: Mapping[str, bool | str]) -> MonitorSettings:
        """From the monitors' ``display_options`` (a value of the wrong type is left at None)."""

        def flag(key: str) -> bool | None:
            value = options.get(key)
            return value if isinstance(value, bool) else None

        def text(key: str) -> str | None:
            value = options.get(key)
            return value if isinstance(value, str) else None

        return cls(
            false_colour=flag("false_colour"),
            saturated=flag("saturated"),
            masks=flag("masks"),
            grid=flag("grid"),
            fisheye_scale=text("fisheye_scale"),
            progress_scale=text("progress_scale"),
            progress_mode=text("progress_mode"),
        )


_FLAGS = ("false_colour", "saturated", "masks", "grid")
_CHOICES = ("fisheye_scale", "progress_scale", "progress_mode")


@dataclass(frozen=True)
class WindowSettings:
    """The operator's choices: ``instrument_choice`` (the plugin chooser's, as ``InstrumentChoice``
    stores it), the scan ``plan`` (as ``ScanPlan.to_dict``; None: the default plan), the ``scan_folder``
    new datasets go to, the ``calibration_file`` last made active (None: the instrument's built-in one),
    and the monitors' display options. The window's geometry and dock layout are Qt's own bytes and stay
    with the window."""

    instrument_choice: dict[str, Any] | None = None
    plan: dict[str, Any] | None = None
    scan_folder: Path = DEFAULT_SCAN_FOLDER
    calibration_file: Path | None = None
    monitors: MonitorSettings = field(default_factory=MonitorSettings)

    @classmethod
    def read(cls, value: Callable[[str], object]) -> WindowSettings:
        """From a store's ``value(key)`` (None for a missing key)."""
        folder = value("scan/folder")
        calibration = value("scan/calibration_file")
        stored = {key: value(f"monitors/{key}") for key in (*_FLAGS, *_CHOICES)}
        monitors = MonitorSettings.from_options(
            {
                key: v
                for key, raw in stored.items()
                if (v := _flag(raw) if key in _FLAGS else _text(raw)) is not None
            }
        )
        return cls(
            instrument_choice=_json_object(value("instrument/choice")),
            plan=_json_object(value("scan/plan")),
            scan_folder=Path(folder) if isinstance(folder, str) and folder else DEFAULT_SCAN_FOLDER,
            calibration_file=Path(calibration) if isinstance(calibration, str) and calibration else None,
            monitors=monitors,
        )

    def values(self) -> Mapping[str, object]:
        """Key -> value for the store (what ``read`` reads back)."""
        out: dict[str, object] = {
            "instrument/choice": json.dumps(self.instrument_choice or {}),
            "scan/folder": str(self.scan_folder),
            "scan/calibration_file": str(self.calibration_file) if self.calibration_file else "",
        }
        if self.plan is not None:
            out["scan/plan"] = json.dumps(self.plan)
        for key in (*_FLAGS, *_CHOICES):
            setting = getattr(self.monitors, key)
            if setting is not None:
                out[f"monitors/{key}"] = setting
        return out


def _json_object(value: object) -> dict[str, Any] | None:
    if not isinstance(value, str) or not value:
        return None
    try:
        parsed = json.loads(value)
    except json.JSONDecodeError:
        return None
    return parsed if isinstance(parsed, dict) else None


def _flag(value: object) -> bool | None:
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.lower() in ("true", "false"):
        return value.lower() == "true"
    return None


def _text(value: object) -> str | None:
    return value if isinstance(value, str) and value else None
