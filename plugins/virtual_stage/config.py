"""The virtual stage's configuration: defaults in resources/config/virtual_stage.toml; pydantic checks it.

A user file holds only the keys it changes; unknown keys are errors (a typo must not silently keep a default).
Errors name the file and the dotted key: ``stage.toml: camera.radius: Input should be greater than 0``.
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from dualstage.instrument.validation import read_settings, validated

Fraction = Annotated[float, Field(ge=0.0, le=1.0)]
Positive = Annotated[float, Field(gt=0.0)]
NonNegative = Annotated[float, Field(ge=0.0)]
Rgb = tuple[Fraction, Fraction, Fraction]
Command = Annotated[int, Field(ge=-32768, le=32767)]

UNKNOWN_KEY = "unknown key (see resources/config/virtual_stage.toml for the keys)"

SCENES = (
    "empty",
    "diffuse-sphere",
    "mirror-sphere",
    "glossy-sphere",
    "glass-sphere",
    "sphere-on-plane",
    "still-life",
)


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SphereConfig(_Section):
    radius_m: Positive
    albedo: tuple[
        Annotated[float, Field(gt=0, lt=1)],
        Annotated[float, Field(gt=0, lt=1)],
        Annotated[float, Field(gt=0, lt=1)],
    ]
    wall_gloss: Annotated[float, Field(ge=0.0, le=0.5)]
    wall_gloss_exponent: Annotated[float, Field(ge=1.0)]
    camera_port_half_angle_deg: Annotated[float, Field(gt=0.0, lt=30.0)]
    laser_port_elevation_deg: Annotated[float, Field(gt=-60.0, lt=60.0)]
    laser_port_half_angle_deg: Annotated[float, Field(gt=0.0, lt=30.0)]
    stand_port_half_angle_deg: Annotated[float, Field(ge=0.0, lt=30.0)]


class LaserConfig(_Section):
    power_w: NonNegative
    max_power_w: Positive
    rgb_weights: Rgb
    beam_diameter_m: Positive
    divergence_mrad: NonNegative
    beam_samples: Annotated[int, Field(ge=1, le=1024)]
    interlock_closed: bool

    @model_validator(mode="after")
    def _check(self) -> LaserConfig:
        if self.power_w > self.max_power_w:
            raise ValueError("power_w must not exceed max_power_w")
        if not math.isclose(sum(self.rgb_weights), 1.0, abs_tol=1e-6):
            raise ValueError(f"rgb_weights must sum to 1, they sum to {sum(self.rgb_weights):.6g}")
        return self


class GalvoConfig(_Section):
    standoff: Annotated[float, Field(gt=0.0, le=1.0)]
    mirror_separation_m: NonNegative
    gain_x_deg: Annotated[float, Field(gt=0.0, le=30.0)]
    gain_y_deg: Annotated[float, Field(gt=0.0, le=30.0)]
    offset_x_deg: Annotated[float, Field(ge=-10.0, le=10.0)]
    offset_y_deg: Annotated[float, Field(ge=-10.0, le=10.0)]
    nonlinearity_x: Annotated[float, Field(ge=-0.2, le=0.2)]
    nonlinearity_y: Annotated[float, Field(ge=-0.2, le=0.2)]
    yaw_deg: Annotated[float, Field(ge=-20.0, le=20.0)]
    pitch_deg: Annotated[float, Field(ge=-20.0, le=20.0)]
    roll_deg: Annotated[float, Field(ge=-180.0, le=180.0)]
    limit_x: tuple[Command, Command]
    limit_y: tuple[Command, Command]
    slew_rate: Positive
    settle_s: NonNegative
    jitter_units: NonNegative

    @model_validator(mode="after")
    def _check(self) -> GalvoConfig:
        for name in ("limit_x", "limit_y"):
            low, high = getattr(self, name)
            if low > high:
                raise ValueError(f"{name}: the lower limit {low} exceeds the upper {high}")
        return self


class CameraConfig(_Section):
    width: Annotated[int, Field(ge=16, le=4096)]
    height: Annotated[int, Field(ge=16, le=4096)]
    cx: float
    cy: float
    radius: Positive
    roll_deg: float
    radial: tuple[float, ...] = ()
    bit_depth: Literal[8, 12]
    response_gamma: Annotated[float, Field(ge=1.0, le=4.0)]
    responsivity: Positive
    full_well_e: Positive
    dn_per_electron: Positive
    black_level_dn: Annotated[int, Field(ge=0, le=1024)]
    read_noise_e: NonNegative
    vignetting: Annotated[float, Field(ge=0.0, lt=1.0)]
    noise: bool
    max_fps: Positive
    exposure_min_s: Positive
    exposure_max_s: Positive
    gain_max: Annotated[float, Field(ge=1.0)]
    dropped_frame_rate: Annotated[float, Field(ge=0.0, lt=1.0)]

    @model_validator(mode="after")
    def _check(self) -> CameraConfig:
        if self.exposure_min_s > self.exposure_max_s:
            raise ValueError("exposure_min_s exceeds exposure_max_s")
        if self.bit_depth == 12 and self.black_level_dn >= 4095:
            raise ValueError("black_level_dn leaves no range below the 12-bit clip")
        if self.bit_depth == 8 and self.black_level_dn != 0:
            raise ValueError("black_level_dn must be 0 in 8-bit mode (the response curve starts at code 0)")
        return self


class StageConfig(_Section):
    """The whole virtual stage; see resources/config/virtual_stage.toml for every key with its unit."""

    seed: Annotated[int, Field(ge=0, lt=2**63)]
    scene: Literal[SCENES]  # type: ignore[valid-type]
    realtime: bool
    sphere: SphereConfig
    laser: LaserConfig
    galvo: GalvoConfig
    camera: CameraConfig

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible copy (tuples become lists), as datasets record it."""
        return self.model_dump(mode="json")


def default_dict() -> dict[str, Any]:
    """The shipped defaults as a plain dict."""
    text = resources.files("dualstage.resources").joinpath("config/virtual_stage.toml").read_text("utf-8")
    return tomllib.loads(text)


def _merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def stage_config(
    overrides: dict[str, Any] | None = None, *, source: str = "virtual stage options"
) -> StageConfig:
    """The defaults updated with ``overrides`` (nested dicts, as TOML gives them), validated."""
    return validated(StageConfig, _merge(default_dict(), overrides or {}), source, unknown=UNKNOWN_KEY)


def load_stage_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> StageConfig:
    """Defaults, then the TOML file at ``path`` (if any), then ``overrides``; errors name the file and key."""
    data: dict[str, Any] = {}
    source = "virtual stage options"
    if path is not None:
        file = Path(path)
        source = str(file)
        data = read_settings(file)
    return stage_config(_merge(data, overrides or {}), source=source)
