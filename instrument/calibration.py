"""The calibration file: everything that turns a scan's raw frames into reflectance functions and rays.

A versioned TOML or JSON file, validated on load (pydantic); errors name the file and the dotted field.
Every dataset embeds the calibration it was scanned with. Sections:

- ``fisheye``: the image circle (``processing.fisheye.FisheyeCalibration``; roll in degrees here).
- ``camera``: black level, electrons per DN, read noise and clip level at gain 1 (the HDR noise model).
  ``camera.response``, for an 8-bit camera (``bit_depth = 8``) with a non-linear response: the inverse
  response, 256 rows (one per code) of 3 values (one per channel), as ``processing.response``'s
  ``calibrate_response`` gives it (value 1 at code 128), finite, non-negative and non-decreasing. Its frames
  are linear only through it, in "code-128 units": ``direct_scale`` is then in those units per second, the
  black level is 0 (code 0 is the response's own) and ``electrons_per_dn`` and ``read_noise_dn`` are not
  used. Empty (the default) for a linear camera, and then left out of ``to_dict``: files written before it
  existed read unchanged and a linear camera's files are written as before, so the version stays 1.
  Processing an 8-bit dataset needs it (``Calibration.camera_response``); a design calibration may lack it.
- ``sphere``: wall albedo per channel, the black ports, and the object's bounding radius (what it hides).
- ``flat_field``: relative sensitivity ``V(r) = 1 - sum_k c_k r^(2k)`` over the normalised image radius ``r``.
- ``radiometry``: ``direct_scale``, DN per second above black at the image centre per unit reflectance
  (1/sr), per channel, at gain 1 and ``reference_power_w`` of laser power: ``k`` of DESIGN "Units".
- ``laser_frame``: the two-mirror scanner model (``processing.laser_frame.TwoMirrorScanner``), which gives
  every galvo command's world ray.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from dualstage.processing.errors import InputError
from dualstage.processing.fisheye import FisheyeCalibration, Port
from dualstage.processing.laser_frame import TwoMirrorScanner

from .validation import read_settings, validated

#: The file format this version reads and writes.
CALIBRATION_VERSION = 1
#: Rows of ``camera.response``: the codes of an 8-bit camera.
RESPONSE_CODES = 256

Positive = Annotated[float, Field(gt=0.0)]
Albedo = Annotated[float, Field(gt=0.0, lt=1.0)]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FisheyeSection(_Section):
    width: Annotated[int, Field(ge=8)]
    height: Annotated[int, Field(ge=8)]
    cx: float
    cy: float
    radius: Positive
    roll_deg: float = 0.0
    radial: tuple[float, ...] = ()


class CameraSection(_Section):
    bit_depth: Annotated[int, Field(ge=8, le=16)]
    black_level_dn: Annotated[float, Field(ge=0.0)]
    electrons_per_dn: Positive
    read_noise_dn: Annotated[float, Field(ge=0.0)]
    saturation_dn: Positive
    response: tuple[tuple[float, float, float], ...] = ()

    @field_validator("response")
    @classmethod
    def _inverse_response(
        cls, value: tuple[tuple[float, float, float], ...], info: ValidationInfo
    ) -> tuple[tuple[float, float, float], ...]:
        if not value:
            return value
        if info.data.get("bit_depth", 8) != 8:
            raise ValueError(
                f"a response of 256 codes is for 8-bit cameras; this camera's bit_depth is "
                f"{info.data['bit_depth']} (a linear camera needs none)"
            )
        if len(value) != RESPONSE_CODES:
            raise ValueError(f"must have {RESPONSE_CODES} rows, one per 8-bit code (got {len(value)})")
        table = np.asarray(value, dtype=np.float64)
        bad = ~np.isfinite(table) | (table < 0)
        if bad.any():
            code, channel = (int(i) for i in np.argwhere(bad)[0])
            raise ValueError(
                f"must be finite and non-negative; code {code}, channel {channel} is not "
                f"(got {float(table[code, channel])!r})"
            )
        falls = np.diff(table, axis=0) < 0
        if falls.any():
            code, channel = (int(i) for i in np.argwhere(falls)[0])
            raise ValueError(
                f"must not decrease from code to code; channel {channel} falls from code {code} to "
                f"{code + 1} (got {table[code, channel]:.6g} then {table[code + 1, channel]:.6g})"
            )
        return value


class PortSection(_Section):
    name: str
    direction: tuple[float, float, float]
    half_angle_deg: Annotated[float, Field(ge=0.0, lt=90.0)]


class SphereSection(_Section):
    albedo: tuple[Albedo, Albedo, Albedo]
    object_radius: Annotated[float, Field(ge=0.0, lt=1.0)]
    ports: tuple[PortSection, ...] = ()


class FlatFieldSection(_Section):
    radial: tuple[float, ...] = ()


class RadiometrySection(_Section):
    direct_scale: tuple[Positive, Positive, Positive]
    reference_power_w: Positive


class LaserFrameSection(_Section):
    position: tuple[float, float, float]
    rotation: tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
    separation: Annotated[float, Field(ge=0.0)]
    gain: tuple[Positive, Positive]
    offset: tuple[float, float]
    nonlinearity: tuple[float, float]


class Calibration(_Section):
    """A whole calibration; ``to_dict()`` is what files and datasets hold."""

    version: int
    source: str = ""
    fisheye: FisheyeSection
    camera: CameraSection
    sphere: SphereSection
    flat_field: FlatFieldSection = FlatFieldSection()
    radiometry: RadiometrySection
    laser_frame: LaserFrameSection

    @field_validator("version")
    @classmethod
    def _known_version(cls, value: int) -> int:
        if value != CALIBRATION_VERSION:
            raise ValueError(f"this dualstage reads calibration version {CALIBRATION_VERSION}, not {value}")
        return value

    def to_dict(self) -> dict[str, Any]:
        data = self.model_dump(mode="json")
        if not data["camera"]["response"]:
            del data["camera"]["response"]  # a linear camera's file stays as it was before the field
        return data

    # --- views for processing ---------------------------------------------------------------------
    def fisheye_calibration(self) -> FisheyeCalibration:
        f = self.fisheye
        return FisheyeCalibration(
            width=f.width,
            height=f.height,
            cx=f.cx,
            cy=f.cy,
            radius=f.radius,
            roll=math.radians(f.roll_deg),
            radial=tuple(f.radial),
        )

    def ports(self) -> tuple[Port, ...]:
        return tuple(
            Port(p.name, p.direction, math.radians(p.half_angle_deg))
            for p in self.sphere.ports
            if p.half_angle_deg
        )

    def flat_field_map(self) -> NDArray[np.float64]:
        """Relative sensitivity per pixel, shape (H, W); 1 where no flat field is known."""
        f = self.fisheye
        rows, cols = np.mgrid[0 : f.height, 0 : f.width]
        r2 = ((cols + 0.5 - f.cx) ** 2 + (rows + 0.5 - f.cy) ** 2) / f.radius**2
        value = np.ones_like(r2)
        for k, c in enumerate(self.flat_field.radial, start=1):
            value -= c * r2**k
        return np.asarray(np.clip(value, 1e-6, None), dtype=np.float64)

    def camera_response(self) -> NDArray[np.float32] | None:
        """The inverse response, shape (256, 3), that makes an 8-bit camera's codes linear; None for a
        linear camera. ``InputError`` naming ``camera.response`` for an 8-bit camera without one."""
        if self.camera.bit_depth != 8:
            return None
        if not self.camera.response:
            raise InputError(
                "calibration: camera.response: an 8-bit camera's codes are linear only through its "
                "response, and this calibration has none; measure it with the calibration's response step "
                "(`dualstage calibrate`, or the calibration wizard) and use that calibration"
            )
        return np.asarray(self.camera.response, dtype=np.float32)

    def scanner(self) -> TwoMirrorScanner:
        return TwoMirrorScanner.from_dict(self.laser_frame.model_dump(mode="python"))

    def rays(
        self, x: NDArray[np.float64], y: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World origins and directions, shape (..., 3), of galvo commands ``x``, ``y``."""
        xs, ys = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        origins, directions = self.scanner().rays(xs.ravel(), ys.ravel())
        return origins.reshape(*xs.shape, 3), directions.reshape(*xs.shape, 3)

    def reflectance_scale(self, *, gain: float, power_w: float) -> NDArray[np.float64]:
        """DN/s at the image centre per unit reflectance, (3,), for this gain and laser power."""
        scale = np.asarray(self.radiometry.direct_scale, dtype=np.float64)
        return np.asarray(scale * gain * power_w / self.radiometry.reference_power_w)


def calibration_from_dict(data: dict[str, Any], *, source: str = "calibration") -> Calibration:
    """Validate ``data``; ``InputError`` naming ``source`` and the field."""
    calibration = validated(Calibration, data, source)
    try:
        calibration.scanner()  # the rotation must be a rotation
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None
    return calibration


def load_calibration(path: str | Path) -> Calibration:
    """Read a ``.toml`` or ``.json`` calibration file."""
    file = Path(path)
    data = read_settings(file)
    if isinstance(data, dict) and "version" not in data and "fisheye" not in data:
        # Most likely another file given by mistake (a scan plan, a stage config): say so, not "12 missing".
        found = ", ".join(sorted(data)[:4]) or "nothing"
        raise InputError(
            f"{file}: not a calibration (it has no 'version' or 'fisheye'; it has {found}): give a file "
            "that dualstage calibrate or the calibration wizard wrote"
        )
    return calibration_from_dict(data, source=str(file))


def save_calibration(calibration: Calibration, path: str | Path) -> Path:
    """Write ``calibration`` to a ``.json`` file (TOML is read, JSON written: no TOML writer is needed)."""
    file = Path(path)
    if file.suffix.lower() != ".json":
        raise InputError(f"{file}: calibration files are written as .json")
    file.write_text(json.dumps(calibration.to_dict(), indent=2) + "\n", "utf-8")
    return file
