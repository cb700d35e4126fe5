"""A measured calibration relights a scan as well as the truth does (issue 6).

A perturbed virtual stage (test_calibration_procedure's perturbations: fisheye centre, radius, roll and
lens, albedo, every galvo parameter) is calibrated from the nominal design, empty; then the same stage
scans a glossy ball, and the scan is processed twice: with the measured calibration embedded and with
the stage's true one. Relit under built-in environments, the two images must agree within 0.5 percentage
points: their relative L2 difference, and the median pixel's relative difference.

Not every pixel: where the ball sends little of the beam toward the camera's wall (a grazing or shadowed
hit, 2 % of the image's mean), the reflectance is a small difference of the frame and the sphere's floor
``rho L_avg``, so the albedo's 0.1-0.3 % error becomes a few percent of that pixel (the same absolute
error as elsewhere). The test prints the largest; the closing note of issue 6 records them.
"""

from __future__ import annotations

import numpy as np
import pytest

from dualstage.instrument.calibration import calibration_from_dict
from dualstage.instrument.calibration_procedure import CalibrationRun
from dualstage.instrument.environment import EnvironmentMap
from dualstage.instrument.process_dataset import process_dataset
from dualstage.instrument.relight_dataset import relight_dataset
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage
from dualstage.plugins.virtual_stage.true_calibration import calibration_for

from ..virtual_datasets import record
from .test_calibration_procedure import _perturbed

FULL_CAMERA = {"width": 384, "height": 384}  # the calibration's own resolution, not the small test camera
REGION_ROWS = 4


def _measured(stage: dict, scene: str) -> dict:
    # The nominal calibration holds what is entered, not measured: the ports, and the object's bounding
    # radius for the scene to be scanned (as `dualstage calibrate` takes it from the plugin's defaults).
    nominal = calibration_from_dict(calibration_for(build_virtual_stage(stage_config({"scene": scene}))))
    instrument = build_virtual_stage(stage_config({**stage, "scene": "empty"}))
    instrument.connect()
    try:
        run = CalibrationRun(instrument, nominal)
        for step in run.steps():
            run.run_step(step.name)
    finally:
        instrument.close()
    return run.calibration(source="test").to_dict()


# One perturbed stage: test_calibration_procedure recovers three (seeds 0-2) parameter by parameter, and a
# second relight here (24 s of the suite) checked the same chain from calibration to relit image.
@pytest.mark.parametrize("seed", [0])
def test_a_measured_calibration_relights_within_half_a_percentage_point_of_the_truth(tmp_path, seed):
    stage = _perturbed(seed)
    stage = {**stage, "camera": {**stage["camera"], **FULL_CAMERA}}
    del stage["scene"], stage["seed"]
    measured = _measured({**stage, "seed": seed}, "glossy-sphere")
    scans = {}
    for name, calibration in (("true", None), ("measured", measured)):
        dataset, _ = record(
            tmp_path / name,
            scene="glossy-sphere",
            rows=REGION_ROWS,
            cols=REGION_ROWS,
            block=(2, 2),
            seed=seed,
            stage=stage,
            calibration=calibration,
        )
        process_dataset(dataset.path)
        scans[name] = dataset
    # the same frames: only the calibration differs
    np.testing.assert_array_equal(scans["true"].frames[...], scans["measured"].frames[...])
    for environment in ("builtin:studio", "builtin:sun-sky", "builtin:directional?angle=2"):
        env = EnvironmentMap.load(environment, size=128)
        truth = relight_dataset(scans["true"].path, env)
        relit = relight_dataset(scans["measured"].path, env)
        l2_pp = 100 * np.linalg.norm(relit - truth) / np.linalg.norm(truth)
        own_pp = 100 * np.abs(relit - truth) / np.abs(truth)
        print(
            f"seed {seed}, {environment}: measured vs true calibration: relative L2 {l2_pp:.3f} pp; "
            f"per pixel median {np.median(own_pp):.3f}, max {own_pp.max():.3f} pp"
        )
        assert l2_pp < 0.5
        assert np.median(own_pp) < 0.5
