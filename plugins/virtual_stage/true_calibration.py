"""The virtual stage's true calibration, as a calibration file would hold it.

Until the calibration wizard (issue 6) measures them, simulated scans are processed with the simulator's
own parameters: the true fisheye, sensor constants, albedo, ports, vignetting, the radiometric scale and the
scanner model. ``dualstage scan`` uses this when no ``--calibration`` is given for the virtual stage.

In 8-bit mode the sensor writes ``z = round(255 x^(1 / gamma))`` for ``x = e gain / full_well`` (clipped at
1), so its inverse response is ``(z / 255)^gamma`` in units of ``x``; scaled as ``calibrate_response``
scales it (1 at code 128), ``camera.response`` is ``(z / 128)^gamma`` and one linear unit is
``full_well (128 / 255)^gamma`` electrons at gain 1: the unit of ``direct_scale`` there.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dualstage.instrument.calibration import CALIBRATION_VERSION, RESPONSE_CODES
from dualstage.instrument.instrument import Instrument

from .simulated_rig import Optics, SimulatedRig

#: Margin on the scene's bounding radius for the region the object hides (its rim pixels are mixed).
HIDDEN_MARGIN = 1.03


def true_calibration_dict(optics: Optics) -> dict[str, Any]:
    """The calibration file contents that describe ``optics`` exactly."""
    config = optics.config
    cam = config.camera
    eight_bit = cam.bit_depth == 8
    scale = (
        np.asarray(config.sphere.albedo)
        * np.asarray(config.laser.rgb_weights)
        * config.laser.power_w
        / (math.pi * config.sphere.radius_m**2)
        * cam.responsivity
        * (1.0 / (cam.full_well_e * (128 / 255) ** cam.response_gamma) if eight_bit else cam.dn_per_electron)
    )
    return {
        "version": CALIBRATION_VERSION,
        "source": f"virtual stage truth (scene {config.scene}, seed {config.seed})",
        "fisheye": {
            "width": cam.width,
            "height": cam.height,
            "cx": cam.cx,
            "cy": cam.cy,
            "radius": cam.radius,
            "roll_deg": cam.roll_deg,
            "radial": list(cam.radial),
        },
        "camera": {
            "bit_depth": cam.bit_depth,
            "black_level_dn": cam.black_level_dn,
            "electrons_per_dn": 1.0 / cam.dn_per_electron,
            "read_noise_dn": cam.read_noise_e * cam.dn_per_electron,
            "saturation_dn": optics.sensor.saturation_dn(1.0),
            **({"response": true_response(cam.response_gamma)} if eight_bit else {}),
        },
        "sphere": {
            "albedo": list(config.sphere.albedo),
            "object_radius": min(0.99, optics.scene.bounding_radius * HIDDEN_MARGIN),
            "ports": [
                {"name": p.name, "direction": list(p.direction), "half_angle_deg": math.degrees(p.half_angle)}
                for p in optics.ports
            ],
        },
        "flat_field": {"radial": [cam.vignetting]},
        "radiometry": {"direct_scale": scale.tolist(), "reference_power_w": config.laser.power_w},
        "laser_frame": optics.galvo.to_dict(),
    }


def true_response(gamma: float) -> list[list[float]]:
    """The 8-bit sensor's inverse response ``(z / 128)^gamma``: 256 rows of 3 channels (see above)."""
    codes = np.arange(RESPONSE_CODES, dtype=np.float64)
    values = (codes / 128.0) ** gamma
    return [[float(v)] * 3 for v in values]


def calibration_for(instrument: Instrument) -> dict[str, Any]:
    """The plugin's ``calibration`` extra: the true calibration of a virtual-stage instrument."""
    rig = getattr(instrument.camera, "rig", None)
    if not isinstance(rig, SimulatedRig):
        raise ValueError("this instrument is not a virtual stage: it has no true calibration")
    return true_calibration_dict(rig.object_optics)  # the scans' object region, also while it is out
