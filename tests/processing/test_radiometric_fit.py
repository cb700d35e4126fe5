"""Black level, flat field, albedo and direct scale: analytic cases, then the virtual stage's truth.

Tolerances come from the noise, never from the outcome: black level and read noise from the sensor model
(Gaussian read noise rounded to whole DN, whose exact variance is summed below), the flat field from the fit's
covariance scaled by its residuals (which must match the predicted shot noise), albedo and direct scale from
the HDR merge's predicted variance. Each is checked at 5 sigma. On 40 perturbed stages (120 channels) the
standardised errors had rms 0.97 (albedo), 0.98 (direct scale), 1.06 (black level), 0.90 (flat field), so
the uncertainties the functions return are honest. The albedo must also be within 2 % (the calibration's
contract), and its 5-sigma bound must be tighter than that for the check to mean something.
"""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.stats import norm

from dualstage.instrument.calibration import calibration_from_dict
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage
from dualstage.plugins.virtual_stage.true_calibration import calibration_for
from dualstage.processing import fisheye
from dualstage.processing.bounce_light import estimate_albedo
from dualstage.processing.errors import InputError
from dualstage.processing.hdr import QUANTISATION_VARIANCE, merge_linear
from dualstage.processing.laser_spot import find_laser_spot
from dualstage.processing.radiometric_fit import black_level, fit_flat_field, flat_field_map
from dualstage.processing.response import calibrate_response
from dualstage.processing.sphere_fit import (
    AlbedoFit,
    fit_albedo,
    fit_direct_scale,
    port_fraction,
    spot_neighbourhood,
)

Z = 5.0  # sigmas


def rounded_variance(sigma, offset=0.0):
    """Exact variance of round(offset + sigma z), z standard normal (Sheppard's 1/12 is only approximate)."""
    n = np.arange(-40, 41)
    p = norm.cdf((n + 0.5 - offset) / sigma) - norm.cdf((n - 0.5 - offset) / sigma)
    mean = (p * n).sum()
    return float((p * (n - mean) ** 2).sum())


# --- black level ------------------------------------------------------------------------------------


def dark_stack(level, sigma, *, frames=3, size=64, fixed=0.0, seed=0):
    rng = np.random.default_rng(seed)
    pattern = fixed * rng.standard_normal((size, size, 3))
    return np.round(level + pattern + sigma * rng.standard_normal((frames, size, size, 3)))


def test_black_level_is_not_quantised_and_its_noise_has_the_rounding_removed():
    dark = dark_stack(64.3, 0.6)
    level = black_level(dark)
    samples = dark.size
    sigma_level = math.sqrt(rounded_variance(0.6, 0.3) / samples)
    assert abs(level.uncertainty_dn / sigma_level - 1) < 0.05
    assert abs(level.dn - 64.3) < Z * sigma_level
    assert np.median(dark) == 64.0  # what a median would have said: 0.3 DN off
    # noise_dn^2 + 1/12 is the measured variance of a sample: exactly the rounded Gaussian's.
    var = level.noise_dn**2 + QUANTISATION_VARIANCE
    frames = dark.shape[0]
    sigma_var = rounded_variance(0.6, 0.3) * math.sqrt(2.0 / (samples / frames * (frames - 1)))
    assert abs(var - rounded_variance(0.6, 0.3)) < Z * sigma_var
    assert level.fixed_pattern_dn < 0.05
    assert level.per_channel.shape == (3,)


def test_black_level_ignores_hot_pixels_and_separates_a_fixed_pattern():
    dark = dark_stack(100.0, 2.0, fixed=1.5, seed=1)
    dark[:, 5:9, 7:11] = 4095  # hot pixels
    dark[1, 30, 30] = 900  # a cosmic ray
    level = black_level(dark)
    assert abs(level.dn - 100.0) < Z * level.uncertainty_dn
    # the fixed pattern stays out of the (temporal) read noise, and shows in its own field
    assert abs(level.noise_dn - 2.0) < 0.02
    assert abs(level.fixed_pattern_dn - 1.5) < 0.05
    mask = np.zeros(dark.shape[1:3], dtype=bool)
    mask[32:, :] = True
    assert abs(black_level(dark, mask=mask).dn - 100.0) < 0.1


def test_black_level_rejects_bad_input():
    with pytest.raises(InputError, match=r"\(D, H, W, C\)"):
        black_level(np.zeros((4, 4, 3)))
    with pytest.raises(InputError, match="clipped at the ADC"):
        black_level(np.clip(dark_stack(0.0, 1.0), 0, None))
    with pytest.raises(InputError, match="mask"):
        black_level(dark_stack(64.0, 1.0), mask=np.zeros((64, 64), dtype=bool))


# --- flat field -------------------------------------------------------------------------------------

CALIB = fisheye.FisheyeCalibration(width=160, height=150, cx=81.3, cy=74.2, radius=72.5, roll=0.1)


def test_flat_field_map_is_the_calibration_files():
    data = calibration_for(
        build_virtual_stage(stage_config({"scene": "empty", "camera": {"vignetting": 0.3}}))
    )
    data["flat_field"]["radial"] = [0.3, -0.05, 0.02]
    cal = calibration_from_dict(data)
    ours = flat_field_map(cal.fisheye_calibration(), cal.flat_field.radial)
    np.testing.assert_array_equal(ours, cal.flat_field_map())


def test_flat_field_fit_recovers_a_two_term_fall_off_to_its_noise():
    rng = np.random.default_rng(2)
    truth = (0.22, 0.06)
    v = flat_field_map(CALIB, truth)
    electrons = np.array([8000.0, 12000.0, 5000.0])  # per channel at the centre, per frame
    frames = rng.poisson(v[None, :, :, None] * electrons * np.array([1.0, 0.5])[:, None, None, None])
    mask = np.broadcast_to(fisheye.valid_mask(CALIB), (2, *v.shape)).copy()
    mask[1, 60:80, 90:120] = False  # a spot masked in one frame only
    fit = fit_flat_field(frames.astype(float), CALIB, mask=mask, terms=2, saturation=math.inf)
    for c, true, sigma in zip(fit.radial, truth, fit.uncertainty, strict=True):
        assert abs(c - true) < Z * sigma
    assert fit.uncertainty[0] < 2e-3
    # residuals are the Poisson noise: rms of 1/sqrt(e) over the samples
    inside = fisheye.valid_mask(CALIB)
    predicted = np.sqrt(np.mean(1.0 / (v[inside][:, None, None] * electrons * np.array([1.0, 0.5])[:, None])))
    assert abs(fit.residual_rel / predicted - 1) < 0.02
    np.testing.assert_allclose(fit.level, np.array([1.0, 0.5])[:, None] * electrons, rtol=2e-3)


def test_flat_field_fit_rejects_clipped_frames_and_bad_options():
    frame = np.repeat(flat_field_map(CALIB, (0.2,))[:, :, None] * 4000.0, 3, axis=2)
    mask = fisheye.valid_mask(CALIB)
    with pytest.raises(InputError, match="clipped"):
        fit_flat_field(np.minimum(frame, 3900.0), CALIB, mask=mask, saturation=3900.0)
    with pytest.raises(InputError, match="terms"):
        fit_flat_field(frame, CALIB, mask=mask, terms=4, saturation=math.inf)
    with pytest.raises(InputError, match="shape"):
        fit_flat_field(frame[:-1], CALIB, mask=mask, saturation=math.inf)
    with pytest.raises(InputError, match="mask"):
        fit_flat_field(frame, CALIB, mask=mask.astype(int), saturation=math.inf)
    with pytest.raises(InputError, match="saturation"):
        fit_flat_field(frame, CALIB, mask=mask, saturation=None)


# --- albedo: the exact balance ----------------------------------------------------------------------

PORTS = (  # large ports on a small image: the pixel-drawn caps are visibly off
    fisheye.Port("camera", (0.0, 0.0, 1.0), math.radians(8.0)),
    fisheye.Port("laser", (math.cos(math.radians(15)), 0.0, math.sin(math.radians(15))), math.radians(6.0)),
    fisheye.Port("stand", (0.0, 0.0, -1.0), math.radians(10.0)),
)


def balanced_frame(rho, direct, *, calib=CALIB, ports=PORTS, vignetting=0.2):
    """The exact empty-sphere radiance (H, W, 3) seen through ``vignetting``, and its spot mask.

    A spot of integral ``direct`` (per channel) on the wall, the floor ``rho A_d / (1 - rho (1 - f))``
    with the ports' exact caps ``f``, ports black: the balance the virtual stage's sphere solves."""
    omega = fisheye.solid_angle_map(calib)
    port = fisheye.port_mask(calib, ports)
    row, col = fisheye.direction_to_pixel(calib, np.array([-0.5, 0.6, -0.3]))
    spot = spot_neighbourhood(calib, float(row), float(col), radius_px=5.0)
    rows, cols = fisheye.pixel_centres(calib)
    shape = np.exp(-((rows - row) ** 2 + (cols - col) ** 2) / (2 * 1.2**2)) * spot
    shape /= (shape * omega).sum()
    rho, direct = np.asarray(rho), np.asarray(direct)
    f = sum((1 - math.cos(p.half_angle)) / 2 for p in ports)
    floor = rho * direct / (4 * math.pi) / (1 - rho * (1 - f))
    wall = fisheye.valid_mask(calib) & ~port
    radiance = np.where(wall[:, :, None], shape[:, :, None] * direct + floor, 0.0)
    v = flat_field_map(calib, (vignetting,))
    return radiance * v[:, :, None], v, spot, floor


def test_albedo_from_the_exact_balance_and_the_pixel_count_bias_it_avoids():
    rho, direct = np.array([0.33, 0.6, 0.95]), np.array([2.0e6, 3.0e6, 1.0e6])
    image, v, spot, floor = balanced_frame(rho, direct)
    fit = fit_albedo(image, np.ones_like(image), CALIB, PORTS, flat_field=v, spot_mask=spot)
    np.testing.assert_allclose(fit.albedo, rho, rtol=1e-12)
    np.testing.assert_allclose(fit.direct, direct, rtol=1e-12)
    np.testing.assert_allclose(fit.floor, floor, rtol=1e-12)
    np.testing.assert_allclose(fit.l_avg, floor / rho, rtol=1e-12)
    assert fit.port_fraction == pytest.approx(port_fraction(PORTS))
    # Counting port pixels instead of the caps gives rho / (1 - rho (f_pixels - f)): 0.03 % high for rho 0.95
    # here (a 72 px image circle), 1e-5 at the stage's 187 px. Small, but a bias the caps do not have.
    omega = fisheye.solid_angle_map(CALIB)
    port = fisheye.port_mask(CALIB, PORTS)
    f_pixels = omega[port].sum() / (4 * math.pi)
    counted = estimate_albedo(image / v[:, :, None], omega, exclude=spot, port_mask=port)
    # (to 1e-6: the pixels' solid angles sum to 4 pi within 5e-8, which the pixel sum also sees)
    np.testing.assert_allclose(counted, rho / (1 - rho * (f_pixels - fit.port_fraction)), rtol=1e-6)
    assert counted[2] / rho[2] - 1 > 2e-4


def test_albedo_uncertainty_matches_the_scatter_of_noisy_frames():
    calib = fisheye.FisheyeCalibration.centred(64)
    ports = PORTS[:1]
    rho, direct = np.array([0.3, 0.6, 0.9]), np.array([1.0, 1.0, 1.0])
    image, v, spot, _ = balanced_frame(rho, direct, calib=calib, ports=ports)
    variance = (0.01 * image.max(axis=(0, 1))) ** 2 + 0.0 * image  # the same noise everywhere
    rng = np.random.default_rng(4)
    fits = [
        fit_albedo(
            image + np.sqrt(variance) * rng.standard_normal(image.shape),
            variance,
            calib,
            ports,
            flat_field=v,
            spot_mask=spot,
        )
        for _ in range(300)
    ]
    albedo = np.array([f.albedo for f in fits])
    predicted = np.mean([f.uncertainty for f in fits], axis=0)
    # the scatter of 300 draws is known to sqrt(1/600) = 4 %
    np.testing.assert_allclose(albedo.std(axis=0) / predicted, 1.0, atol=Z * 0.041)
    np.testing.assert_allclose(albedo.mean(axis=0), rho, atol=Z * predicted.max() / math.sqrt(300))


def test_albedo_rejects_a_clipped_spot_and_a_bad_mask():
    rho, direct = np.array([0.5, 0.5, 0.5]), np.array([1.0, 1.0, 1.0])
    image, v, spot, _ = balanced_frame(rho, direct)
    variance = np.ones_like(image)
    clipped = variance.copy()
    clipped[spot] = np.inf
    with pytest.raises(InputError, match="shorter exposure"):
        fit_albedo(image, clipped, CALIB, PORTS, flat_field=v, spot_mask=spot)
    leak = variance.copy()
    leak[~spot & fisheye.valid_mask(CALIB) & ~fisheye.port_mask(CALIB, PORTS)] = np.inf
    with pytest.raises(InputError, match="outside spot_mask"):
        fit_albedo(image, leak, CALIB, PORTS, flat_field=v, spot_mask=spot)
    with pytest.raises(InputError, match="spot_mask"):
        fit_albedo(image, variance, CALIB, PORTS, flat_field=v, spot_mask=np.zeros(v.shape, dtype=bool))
    with pytest.raises(InputError, match="not an albedo"):
        fit_albedo(image * ~spot[:, :, None], variance, CALIB, PORTS, flat_field=v, spot_mask=spot)
    with pytest.raises(InputError, match="overlap"):
        port_fraction([PORTS[0], fisheye.Port("near", (0.1, 0.0, 1.0), math.radians(3.0))])


def test_direct_scale_refers_the_spot_to_the_reference_power_and_gain():
    one = AlbedoFit(
        albedo=np.full(3, 0.5),
        l_avg=np.ones(3),
        floor=np.ones(3),
        direct=np.array([2.0, 3.0, 4.0]),
        uncertainty=np.full(3, 1e-3),
        direct_uncertainty=np.array([0.1, 0.1, 0.2]),
        port_fraction=0.0,
        floor_pixels=1000,
    )
    other = AlbedoFit(**{**one.__dict__, "direct": np.array([2.2, 3.0, 4.4])})
    scale = fit_direct_scale([one, other], power_w=0.004, reference_power_w=0.005, gain=2.0)
    np.testing.assert_allclose(scale.direct_scale, np.array([2.1, 3.0, 4.2]) * 0.005 / 0.008)
    np.testing.assert_allclose(scale.uncertainty, np.array([0.1, 0.1, 0.2]) / math.sqrt(2) * 0.625)
    with pytest.raises(InputError, match="power_w"):
        fit_direct_scale(one, power_w=0.0, reference_power_w=0.005)


# --- the virtual stage ------------------------------------------------------------------------------

#: Perturbed stages: albedo, vignetting, black level (DN), the power the truth refers to and the power the
#: frames are taken at (mW).
CASES = [
    {"seed": 1, "albedo": (0.33, 0.33, 0.33), "vignetting": 0.25, "black": 64, "reference": 5, "power": 5},
    {"seed": 2, "albedo": (0.52, 0.61, 0.45), "vignetting": 0.12, "black": 100, "reference": 8, "power": 4},
    {"seed": 3, "albedo": (0.90, 0.85, 0.94), "vignetting": 0.38, "black": 24, "reference": 3, "power": 6},
    {"seed": 4, "albedo": (0.21, 0.27, 0.18), "vignetting": 0.05, "black": 180, "reference": 12, "power": 8},
]
DARK_FRAMES, SHORT_FRAMES = 3, 8


@pytest.fixture(scope="module", params=CASES, ids=lambda c: f"seed{c['seed']}")
def measured(request):
    """The calibration run on one perturbed empty stage, as an operator would: measured black level,
    auto-exposure from two probes, the flat field from long frames, the albedo from an HDR bracket."""
    case = request.param
    config = stage_config(
        {
            "scene": "empty",
            "seed": case["seed"],
            "sphere": {"albedo": list(case["albedo"])},
            "camera": {"vignetting": case["vignetting"], "black_level_dn": case["black"]},
            "laser": {"power_w": case["reference"] * 1e-3},
        }
    )
    inst = build_virtual_stage(config)
    inst.connect()
    truth = calibration_from_dict(calibration_for(inst))
    calib, ports = truth.fisheye_calibration(), truth.ports()
    camera = inst.camera

    def grab(seconds, count=1):
        camera.set_exposure(seconds)
        return np.stack([camera.grab().image for _ in range(count)])

    inst.laser.set_enabled(False)
    dark = grab(1e-3, DARK_FRAMES)
    level = black_level(dark)
    power = case["power"] * 1e-3
    inst.laser.set_power(power)
    inst.laser.set_enabled(True)
    inst.galvo.move(0, 0)
    inst.galvo.wait_settled()
    wall = fisheye.wall_mask(calib, ports)
    clip = truth.camera.saturation_dn
    shortest = camera.limits.exposure_min
    probe = grab(shortest)[0] - level.dn
    spot = find_laser_spot(probe, valid=wall)
    t_short = max(shortest, shortest * 0.5 * (clip - level.dn) / probe.max())
    floor_probe = np.median((grab(1e-4)[0] - level.dn)[wall], axis=0).max()
    t_long = 1e-4 * 0.45 * (clip - level.dn) / floor_probe
    near = spot_neighbourhood(calib, spot.row, spot.col, radius_px=6.0)
    long = grab(t_long, 2) - level.dn
    flat_fit = fit_flat_field(long, calib, mask=wall & ~near, saturation=clip - level.dn)
    flat_fit2 = fit_flat_field(long, calib, mask=wall & ~near, terms=2, saturation=clip - level.dn)
    times = [t_short] * SHORT_FRAMES + [math.sqrt(t_short * t_long), t_long]
    bracket = np.concatenate([grab(t_short, SHORT_FRAMES), grab(times[-2]), grab(t_long)])
    hdr = merge_linear(
        bracket,
        times,
        black_level=level.dn,
        saturation=clip,
        gain=truth.camera.electrons_per_dn,
        read_noise=level.noise_dn,
    )
    flat = flat_field_map(calib, flat_fit.radial)
    albedo = fit_albedo(hdr.radiance, hdr.variance, calib, ports, flat_field=flat, spot_mask=near)
    scale = fit_direct_scale(albedo, power_w=power, reference_power_w=truth.radiometry.reference_power_w)
    return SimpleNamespace(
        case=case,
        truth=truth,
        calib=calib,
        dark=dark,
        level=level,
        long=long,
        wall=wall & ~near,
        flat=flat_fit,
        flat2=flat_fit2,
        albedo=albedo,
        scale=scale,
    )


def test_virtual_stage_black_level_and_read_noise(measured):
    truth, level = measured.truth, measured.level
    sigma_r = truth.camera.read_noise_dn
    samples = measured.dark.size
    assert abs(level.dn - truth.camera.black_level_dn) < Z * math.sqrt(rounded_variance(sigma_r) / samples)
    # the stage rounds Gaussian read noise: its sample variance is the exact rounded variance
    variance = level.noise_dn**2 + QUANTISATION_VARIANCE
    sigma_var = rounded_variance(sigma_r) * math.sqrt(2.0 / (samples / DARK_FRAMES * (DARK_FRAMES - 1)))
    assert abs(variance - rounded_variance(sigma_r)) < Z * sigma_var
    assert level.fixed_pattern_dn < 0.05


def test_virtual_stage_flat_field(measured):
    truth, flat = measured.truth, measured.flat
    (c1,) = flat.radial
    assert abs(c1 - truth.flat_field.radial[0]) < Z * flat.uncertainty[0]
    # the floor is flat to the shot and read noise: nothing left for a missing term or a spot
    v = flat_field_map(measured.calib, flat.radial)[measured.wall]
    mean_dn = flat.level[:, None, :] * v[None, :, None]
    noise = mean_dn / truth.camera.electrons_per_dn + truth.camera.read_noise_dn**2 + QUANTISATION_VARIANCE
    predicted = math.sqrt(float(np.mean(noise / mean_dn**2)))
    assert abs(flat.residual_rel / predicted - 1) < 0.02
    # a second term is not needed: zero within its noise, and the first unchanged
    c1b, c2 = measured.flat2.radial
    assert abs(c2) < Z * measured.flat2.uncertainty[1]
    assert abs(c1b - truth.flat_field.radial[0]) < Z * measured.flat2.uncertainty[0]


def test_virtual_stage_albedo(measured):
    true = np.asarray(measured.truth.sphere.albedo)
    fit = measured.albedo
    error = fit.albedo / true - 1
    assert np.all(Z * fit.uncertainty / true < 0.02)  # the 5-sigma check below is stricter than 2 %
    assert np.all(np.abs(error) < 0.02)
    assert np.all(np.abs(fit.albedo - true) < Z * fit.uncertainty)


def test_virtual_stage_direct_scale(measured):
    true = np.asarray(measured.truth.radiometry.direct_scale)
    scale = measured.scale
    assert scale.reference_power_w == measured.truth.radiometry.reference_power_w
    assert np.all(np.abs(scale.direct_scale - true) < Z * scale.uncertainty)
    assert np.all(scale.uncertainty / true < 0.01)


def test_virtual_stage_8bit_response_from_an_empty_sphere_sweep_needs_no_wrapper():
    """``calibrate_response`` takes the lit empty sphere's exposure sweep as it is (no fit_response)."""
    config = stage_config({"scene": "empty", "seed": 5, "camera": {"bit_depth": 8, "black_level_dn": 0}})
    inst = build_virtual_stage(config)
    inst.connect()
    inst.laser.set_enabled(True)
    inst.galvo.move(0, 0)
    inst.galvo.wait_settled()
    times = 4e-4 * 2.0 ** np.arange(-5.0, 7.0, 0.5)  # the floor from code ~6 to the clip
    images = []
    for seconds in times:
        inst.camera.set_exposure(float(seconds))
        images.append(inst.camera.grab().image)
    response = calibrate_response(np.stack(images), times)
    codes = np.arange(16, 241)
    error = np.abs(np.log(response[codes]) - np.log((codes / 128.0) ** config.camera.response_gamma)[:, None])
    # the rounding bound of tests/processing/test_response.py: 2 (hb(z) + hb(128)), hb = |d ln f^-1 / dz| / 2
    half_bin = config.camera.response_gamma / (2.0 * codes)
    bound = 2.0 * (half_bin + config.camera.response_gamma / 256.0)
    assert np.all(error < bound[:, None])
