"""Frames of the virtual stage through processing/: the paper's section 6 and the ground truth.

Tolerances come from the noise model: the HDR merge returns each pixel's variance, from which the expected
relative L2 error of a noisy reconstruction follows; the checks require both the issue's bound and
agreement with that prediction.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from dualstage.instrument.instrument import Instrument
from dualstage.plugins.virtual_stage.sphere_optics import wall_gloss_factor
from dualstage.plugins.virtual_stage.truth import StageTruth
from dualstage.processing import bounce_light, fisheye, hdr


def _bracket(instrument: Instrument, command: tuple[int, int], times: list[float]) -> hdr.HdrMerge:
    instrument.laser.set_enabled(True)
    instrument.galvo.move(*command)
    instrument.galvo.wait_settled()
    frames = []
    for t in times:
        instrument.camera.set_exposure(t)
        frames.append(instrument.camera.grab().image)
    d = instrument.camera.describe()
    return hdr.merge_linear(
        np.stack(frames),
        times,
        black_level=d["black_level_dn"],
        saturation=d["saturation_dn"],
        gain=d["electrons_per_dn"],
        read_noise=d["read_noise_dn"],
    )


def _truth(instrument: Instrument) -> StageTruth:
    rig = instrument.camera.rig  # type: ignore[attr-defined]
    return StageTruth(rig.config, optics=rig.optics)


def _reached(instrument: Instrument) -> tuple[float, float]:
    return instrument.camera.rig.galvo_position  # type: ignore[attr-defined,no-any-return]


@pytest.mark.parametrize("noise", [False, True])
def test_empty_sphere_wall_away_from_the_spot_is_rho_l_avg(make_stage, noise: bool) -> None:
    instrument, config = make_stage({"scene": "empty", "camera": {"noise": noise}})
    watts = 1e-4  # low power, so that 10 us does not clip the direct spot
    instrument.laser.set_power(watts)
    merged = _bracket(instrument, (6000, -4000), [1e-5, 1e-4, 1e-3, 1e-2, 0.1])
    truth = _truth(instrument)
    assert not merged.clipped.any()
    x = merged.radiance / truth.flat_field()[..., None]
    omega = fisheye.solid_angle_map(truth.calibration)
    l_avg = bounce_light.average_radiance(x, omega, port_mask=truth.port_mask())
    rho = np.asarray(config.sphere.albedo)
    spot = truth.reflectance_function(*_reached(instrument)).max(axis=2) > 0
    wall = truth.wall_visible() & ~ndimage.binary_dilation(spot, iterations=6)
    ratio = x[wall] / (rho * l_avg)
    # L_avg from the frame agrees with the simulator's exact balance.
    exact = truth.average_radiance(*_reached(instrument), watts=watts)
    exact_dn = exact * config.camera.responsivity * config.camera.dn_per_electron
    if not noise:
        # Every wall pixel, not just on average: only rounding to whole DN (0.5 DN of ~90) remains.
        assert np.all(np.abs(ratio - 1) < 0.01)
        np.testing.assert_allclose(l_avg, exact_dn, rtol=1e-3)
    else:
        sigma = np.sqrt(merged.variance[wall]) / truth.flat_field()[wall][:, None] / (rho * l_avg)
        # The mean over ~100k pixels is within 4 sigma of the noise of L_avg (the spot's shot noise, ~0.5 %)
        # and of the mean itself.
        spot_sigma = np.sqrt(np.sum(merged.variance[spot] * omega[spot][:, None] ** 2, axis=0))
        l_avg_sigma = spot_sigma / (4 * np.pi) / l_avg
        bound = 4 * np.hypot(l_avg_sigma, np.sqrt(np.mean(sigma**2, axis=0) / wall.sum()))
        assert np.all(np.abs(ratio.mean(axis=0) - 1) < bound)
        # Per pixel, the scatter is the predicted noise.
        np.testing.assert_allclose(np.std(ratio - 1, axis=0), np.sqrt(np.mean(sigma**2, axis=0)), rtol=0.05)
        np.testing.assert_allclose(l_avg, exact_dn, rtol=4 * l_avg_sigma.max())


@pytest.mark.parametrize(
    ("scene", "times"),
    [("diffuse-sphere", [0.002, 0.008, 0.032]), ("glossy-sphere", [0.0005, 0.004, 0.032])],
)
@pytest.mark.parametrize("command", [(2000, 3000), (-6000, -1500)])
def test_processed_frames_match_the_ground_truth(make_stage, scene, times, command) -> None:
    instrument, config = make_stage({"scene": scene, "seed": 11})
    merged = _bracket(instrument, command, times)
    truth = _truth(instrument)
    calib = truth.calibration
    x = merged.radiance / truth.flat_field()[..., None]
    omega = fisheye.solid_angle_map(calib)
    hidden = fisheye.object_mask(calib, 1.02 * instrument.description["scene"]["bounding_radius"])
    l_avg = bounce_light.average_radiance(x, omega, port_mask=truth.port_mask(), fill_mask=hidden)
    rho = np.asarray(config.sphere.albedo)
    measured = bounce_light.subtract_bounce_light(x, rho, l_avg) / truth.direct_scale()
    expected = truth.reflectance_function(*_reached(instrument))
    valid = truth.wall_visible() & ~hidden
    error = np.sqrt(np.sum((measured - expected)[valid] ** 2) / np.sum(expected[valid] ** 2))
    variance = merged.variance / truth.flat_field()[..., None] ** 2 / truth.direct_scale() ** 2
    predicted = np.sqrt(np.sum(variance[valid]) / np.sum(expected[valid] ** 2))
    assert error < 0.02
    # The error is the sensor noise and nothing else: within 5 % of the noise model's prediction.
    assert abs(error / predicted - 1) < 0.05


def test_glossy_wall_changes_only_what_the_camera_sees_of_direct_light(make_stage) -> None:
    lambertian, _ = make_stage({"scene": "empty", "camera": {"noise": False}})
    glossy, config = make_stage(
        {
            "scene": "empty",
            "camera": {"noise": False},
            "sphere": {"wall_gloss": 0.3, "wall_gloss_exponent": 10},
        }
    )
    optics_l = lambertian.camera.rig.optics
    optics_g = glossy.camera.rig.optics
    position = (4000.0, -3000.0)
    power = optics_l.channel_power(1e-3)
    reflectance = optics_l.reflectance(*position)
    flat = optics_l.sphere.radiance(reflectance, power)
    shiny = optics_g.sphere.radiance(reflectance, power)
    floor = optics_l.sphere.albedo * optics_l.sphere.average_radiance(reflectance, power)
    factor = wall_gloss_factor(config.sphere, optics_g.pixels)
    wall = optics_l.pixels.wall_visible
    # The uniform floor is the same; the direct part is scaled by the lobe, pixel by pixel.
    np.testing.assert_allclose(
        (shiny - floor)[wall], ((flat - floor) * factor[:, None])[wall], rtol=1e-5, atol=1e-9
    )
    assert factor.min() < 0.75 and factor.max() > 2.0
