"""The calibration's acquisitions on a perturbed virtual stage, against its truth.

The stage's fisheye (centre, radius, roll, the lens's radial deviation), sphere albedo and galvo (pose,
gains, offsets, separation, nonlinearity) are moved off their defaults; the run starts from the nominal
(default) calibration, as a rig starts from its design, and must recover the truth: centre 0.2 px, radius
0.1 %, roll 0.1 deg, albedo 2 %, rays 0.05 deg RMS and 0.1 deg max over the scan region (issue 6).
"""

from __future__ import annotations

import numpy as np
import pytest

from dualstage.instrument.calibration import calibration_from_dict
from dualstage.instrument.calibration_procedure import CalibrationRun
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage
from dualstage.plugins.virtual_stage.true_calibration import calibration_for
from dualstage.processing.laser_frame_fit import ray_errors_deg
from dualstage.processing.laser_lens_fit import radial_error_px

SCAN = np.array([(x, y) for y in np.linspace(-12000, 12000, 13) for x in np.linspace(-12000, 12000, 13)])


def _perturbed(seed: int) -> dict:
    rng = np.random.default_rng(100 + seed)
    return {
        "scene": "empty",
        "seed": seed,
        "sphere": {"albedo": [rng.uniform(0.25, 0.5) for _ in range(3)]},
        "camera": {
            "cx": 193.6 + rng.uniform(-3, 3),
            "cy": 190.8 + rng.uniform(-3, 3),
            "radius": rng.uniform(182, 188),
            "roll_deg": rng.uniform(-6, 6),
            "radial": [0.015 + rng.uniform(-0.02, 0.02), -0.008 + rng.uniform(-0.015, 0.015)],
        },
        "galvo": {
            "standoff": rng.uniform(0.03, 0.07),
            "mirror_separation_m": rng.uniform(0.009, 0.016),
            "gain_x_deg": rng.uniform(11.0, 13.0),
            "gain_y_deg": rng.uniform(11.0, 13.0),
            "offset_x_deg": rng.uniform(-1.5, 1.5),
            "offset_y_deg": rng.uniform(-1.5, 1.5),
            "nonlinearity_x": rng.uniform(-0.04, 0.04),
            "nonlinearity_y": rng.uniform(-0.04, 0.04),
            "yaw_deg": rng.uniform(-2, 2),
            "pitch_deg": rng.uniform(-2, 2),
            "roll_deg": rng.uniform(-3, 3),
        },
    }


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_step_recovers_a_perturbed_stage(seed):
    nominal = calibration_from_dict(calibration_for(build_virtual_stage(stage_config({"scene": "empty"}))))
    instrument = build_virtual_stage(stage_config(_perturbed(seed)))
    truth = calibration_from_dict(calibration_for(instrument))
    instrument.connect()
    try:
        run = CalibrationRun(instrument, nominal)
        results = {step.name: run.run_step(step.name) for step in run.steps()}
    finally:
        instrument.close()
    dark, sphere, laser = results["dark"], results["sphere"], results["laser_frame"]
    measured = run.calibration()
    assert abs(dark.values["black_level_dn"] - truth.camera.black_level_dn) < 0.5
    f, t = measured.fisheye, truth.fisheye
    errors = {
        "centre_px": float(np.hypot(f.cx - t.cx, f.cy - t.cy)),
        "radius_rel": abs(f.radius / t.radius - 1.0),
        "roll_deg": abs(f.roll_deg - t.roll_deg),
        "lens_px": radial_error_px(measured.fisheye_calibration(), truth.fisheye_calibration()),
        "nominal_lens_px": radial_error_px(nominal.fisheye_calibration(), truth.fisheye_calibration()),
    }
    rays = ray_errors_deg(measured.scanner(), truth.scanner(), SCAN)
    print(
        f"seed {seed}: {errors}, rays {np.sqrt(np.mean(rays.direction_deg**2)):.4f} rms "
        f"{rays.direction_deg.max():.4f} max deg, {laser.lines[0]}"
    )
    assert errors["centre_px"] < 0.2
    assert errors["radius_rel"] < 1e-3
    assert errors["roll_deg"] < 0.1
    # the lens: each radius within 0.1 px (the nominal lens is 0.5 to 2 px off)
    assert errors["lens_px"] < 0.1 < errors["nominal_lens_px"]
    assert np.sqrt(np.mean(rays.direction_deg**2)) < 0.05
    assert rays.direction_deg.max() < 0.1
    assert laser.figures["coverage"] > 0.9
    albedo_error = np.abs(np.asarray(sphere.values["albedo"]) / np.asarray(truth.sphere.albedo) - 1.0)
    print(f"seed {seed}: albedo error {albedo_error}, {sphere.lines}")
    assert albedo_error.max() < 0.02
    # the flat field's coefficient and the radiometric scale, within 5 sigma of what the helpers' own tests
    # measured (6e-5 and 0.3 %): 3e-4 and 1.5 %
    assert abs(sphere.values["flat_field"][0] - truth.flat_field.radial[0]) < 3e-4
    scale_error = np.abs(
        np.asarray(sphere.values["direct_scale"]) / np.asarray(truth.radiometry.direct_scale) - 1
    )
    assert scale_error.max() < 0.015
