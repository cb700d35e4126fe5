"""The sensor model: mean and variance of the raw values against the documented noise model."""

from __future__ import annotations

import numpy as np

from dualstage.plugins.virtual_stage.camera_model import POISSON_BELOW, Sensor
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.processing.fisheye import FisheyeCalibration


def test_raw_values_follow_the_noise_model() -> None:
    camera = stage_config({"camera": {"vignetting": 0.0}}).camera
    calib = FisheyeCalibration.centred(64)
    valid = np.ones((64, 64), dtype=bool)  # every pixel lit alike: each frame is 12288 samples of one level
    sensor = Sensor(camera, calib, valid)
    g = camera.dn_per_electron
    rng = np.random.default_rng(1)
    for electrons in (0.0, 3.0, POISSON_BELOW - 1, POISSON_BELOW + 1, 400.0, 5000.0):
        radiance = np.full((64, 64, 3), electrons / camera.responsivity, dtype=np.float32)
        frames = np.stack([sensor.expose(radiance, 1.0, 1.0, rng)[0] for _ in range(8)]).astype(np.float64)
        n = frames.size
        mean_model = camera.black_level_dn + g * electrons
        var_model = g**2 * (electrons + camera.read_noise_e**2) + 1 / 12  # shot + read + rounding
        assert abs(frames.mean() - mean_model) < 4 * np.sqrt(var_model / n) + 1e-9, electrons
        # The sample variance of n normal-ish values has sd var sqrt(2 / n); allow 5 of them.
        assert abs(frames.var() / var_model - 1) < 5 * np.sqrt(2 / n), electrons


def test_clipping_and_the_saturated_fraction() -> None:
    camera = stage_config().camera
    sensor = Sensor(camera, FisheyeCalibration.centred(32), np.ones((32, 32), dtype=bool))
    radiance = np.zeros((32, 32, 3), dtype=np.float32)
    radiance[:8] = 10 * camera.full_well_e / camera.responsivity
    frame, saturated = sensor.expose(radiance, 1.0, 1.0, np.random.default_rng(0))
    clip = camera.black_level_dn + round(camera.dn_per_electron * camera.full_well_e)
    assert sensor.saturation_dn(1.0) == clip
    assert np.all(frame[:8] == clip) and saturated == 0.25
    # With gain 2 the ADC clips first, at 4095.
    frame, _ = sensor.expose(radiance, 1.0, 2.0, None)
    assert sensor.saturation_dn(2.0) == 4095 and np.all(frame[:8] == 4095)
