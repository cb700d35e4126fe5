"""The ``virtual-stage`` instrument plugin: galvo, camera and laser on one simulated rig.

Options (all optional): ``config`` (a TOML file with the keys to change, see
resources/config/virtual_stage.toml), ``scene``, ``seed``, ``realtime``, and ``overrides`` (nested mapping of
keys, as in the TOML file; applied last).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from dualstage.instrument.instrument import Instrument
from dualstage.instrument.plugin import OptionSpec, PluginKind, PluginSpec, check_options, package_version

from .config import SCENES, StageConfig, default_dict, load_stage_config
from .devices import VirtualCamera, VirtualGalvo, VirtualLaser
from .object_holder import VirtualObjectHolder
from .simulated_rig import SimulatedRig
from .true_calibration import calibration_for
from .truth_service import truth

_SHIPPED = default_dict()  # resources/config/virtual_stage.toml: the defaults the options show
OPTIONS: dict[str, str | OptionSpec] = {
    "config": "TOML file of virtual-stage keys to change (defaults: resources/config/virtual_stage.toml)",
    "scene": OptionSpec("the object in the sphere", default=_SHIPPED["scene"], choices=SCENES),
    "seed": OptionSpec("integer seed of all simulated noise", default=_SHIPPED["seed"]),
    "realtime": OptionSpec(
        "true: wait in wall-clock time for moves and exposures",
        default=_SHIPPED["realtime"],
        choices=(False, True),
    ),
    "overrides": "nested mapping of keys to change, applied last",
}


def stage_from_options(options: Mapping[str, Any]) -> StageConfig:
    """The validated configuration the options describe; ``ValueError`` names a bad option or key."""
    check_options("virtual-stage", options, OPTIONS)
    overrides: dict[str, Any] = {}
    for key in ("scene", "seed", "realtime"):
        if key in options:
            overrides[key] = options[key]
    extra = options.get("overrides", {})
    if not isinstance(extra, Mapping):
        raise ValueError("plugin virtual-stage: option overrides must be a mapping of keys")
    for key, value in extra.items():
        overrides[key] = value
    return load_stage_config(options.get("config"), overrides)


def build_virtual_stage(config: StageConfig) -> Instrument:
    """An ``Instrument`` of the three virtual devices on a new rig for ``config``."""
    rig = SimulatedRig(config)
    return Instrument(
        galvo=VirtualGalvo(rig),
        camera=VirtualCamera(rig),
        laser=VirtualLaser(rig),
        description={
            "kind": "virtual stage",
            "virtual_stage": config.to_dict(),
            "scene": rig.optics.scene.describe(),
            "true_calibration": rig.optics.calib.to_dict(),
        },
        contents=VirtualObjectHolder(rig),
    )


def _create(options: Mapping[str, Any]) -> Instrument:
    return build_virtual_stage(stage_from_options(options))


PLUGIN = PluginSpec(
    name="virtual-stage",
    kind=PluginKind.INSTRUMENT,
    version=package_version(),
    summary="simulated dual light stage: ray-traced scenes, integrating sphere, noisy fisheye camera",
    create=_create,
    options=OPTIONS,
    extras={"calibration": calibration_for, "truth": truth},
)
