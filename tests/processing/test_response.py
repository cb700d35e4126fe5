"""Camera-response recovery against synthetic 8-bit cameras whose response is known exactly."""

import numpy as np
import pytest

from dualstage.processing.errors import InputError
from dualstage.processing.response import (
    calibrate_response,
    linearity_per_code,
    linearize,
    merge_nonlinear,
    merge_nonlinear_hdr,
)

TIMES = np.array([1 / 64, 1 / 16, 1 / 4, 1.0, 4.0, 16.0])
CHECKED = slice(16, 241)  # codes whose hat weight is at least 1/8 of the peak: the solver's data live here


def gamma(x):
    return np.clip(x, 0.0, 1.0) ** (1 / 2.2)


def filmic(x):
    # Narkowicz's fit of the ACES filmic curve: a toe, a linear middle and a shoulder; clipped at white.
    return np.clip(x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0)


def _true_inverse(curve):
    """ln f^-1 at every code, by inverting the (increasing) curve on a fine grid; shape (256,)."""
    exposures = np.logspace(-7, 1, 400001)
    return np.log(np.interp(np.arange(256) / 255, curve(exposures), exposures))


def _half_bin(log_inverse):
    # Rounding to whole codes leaves ln f^-1 known to +-half a code: half the local slope per code.
    return 0.5 * np.abs(np.gradient(log_inverse))


@pytest.fixture(scope="module", params=[gamma, filmic], ids=["gamma", "filmic"])
def camera(request):
    rng = np.random.default_rng(1997)
    scene = np.exp(rng.uniform(np.log(1e-2), np.log(1.0), (120, 160, 3)))  # two decades of radiance
    images = np.stack([np.round(255 * request.param(scene * t)).astype(np.uint8) for t in TIMES])
    log_inv = _true_inverse(request.param)
    return scene, images, log_inv, calibrate_response(images, TIMES)


def _tolerance(log_inv):
    # A least-squares g(z) of codes rounded to z lies within z's bin (+-hb(z)); normalising at code 128 adds
    # +-hb(128); the solver's per-sample log exposures are themselves fitted to rounded codes, which can
    # shift the curve by as much again. So |error| <= 2 (hb(z) + hb(128)).
    hb = _half_bin(log_inv)
    return 2.0 * (hb + hb[128])


def test_recovered_inverse_response_matches_the_truth_within_the_quantisation_bound(camera):
    _, _, log_inv, response = camera
    assert response.shape == (256, 3)
    assert response.dtype == np.float32
    np.testing.assert_allclose(response[128], 1.0, rtol=1e-6)
    error = np.log(response[CHECKED]) - (log_inv[CHECKED, None] - log_inv[128])
    assert np.all(np.abs(error) <= _tolerance(log_inv)[CHECKED, None])


def test_linearised_frames_are_proportional_to_exposure_time(camera):
    _, images, log_inv, response = camera
    tol = _tolerance(log_inv) - 2 * _half_bin(log_inv)[128] + _half_bin(log_inv)  # no normalisation term
    checked_pairs = 0
    for k in range(len(TIMES) - 1):
        a, b = images[k], images[k + 1]
        both = (a >= 16) & (a <= 240) & (b >= 16) & (b <= 240)
        if both.sum() < 1000:  # the filmic curve's short latitude leaves some pairs without common pixels
            continue
        checked_pairs += 1
        ratio = np.log(linearize(b, response) / linearize(a, response))[both]
        expected = np.log(TIMES[k + 1] / TIMES[k])
        # Per pixel: the response error and the rounding of each of the two codes.
        bound = (tol[a] + tol[b])[both]
        assert np.all(np.abs(ratio - expected) <= bound)
        # Rounding errors are symmetric, so the median ratio is the exposure ratio to within the
        # response error at mid codes.
        assert abs(np.median(ratio) - expected) < tol[64:193].max()
    assert checked_pairs >= 3


def test_merged_bracket_is_proportional_to_scene_radiance(camera):
    scene, images, log_inv, response = camera
    merged = merge_nonlinear(images, TIMES, response)
    assert merged.shape == scene.shape
    # The response is 1 at code 128, so merged * f^-1(128) is the scene radiance itself.
    log_err = np.log(merged) + log_inv[128] - np.log(scene)
    # The merge is a hat-weighted mean of per-image estimates, each off by at most the response error
    # plus the rounding of its code: its error is at most the same weighted mean of those bounds.
    hat = np.minimum(np.arange(256), 255 - np.arange(256)).astype(float)
    per_code = _tolerance(log_inv) + _half_bin(log_inv)
    bound = (hat[images] * per_code[images]).sum(axis=0) / hat[images].sum(axis=0)
    # Only pixels with at least one well-exposed code: the filmic toe crushes the darkest ones to codes < 16
    # at every exposure, where the response is not constrained.
    seen = ((images >= CHECKED.start) & (images < CHECKED.stop)).any(axis=0)
    assert seen.mean() > 0.99
    assert np.all(np.abs(log_err[seen]) <= bound[seen])


def test_linearize_is_a_lookup_and_leaves_input_alone():
    response = np.tile(np.linspace(0.0, 2.0, 256, dtype=np.float32)[:, None], (1, 3))
    response[:, 1] *= 2
    image = np.array([[[0, 128, 255]]], dtype=np.uint8)
    before = image.copy()
    out = linearize(image, response)
    np.testing.assert_array_equal(image, before)
    np.testing.assert_allclose(out, [[[0.0, 2 * 2 * 128 / 255, 2.0]]], rtol=1e-6)


def test_merge_of_pixels_clipped_everywhere_takes_the_shortest_exposure():
    response = np.tile(np.linspace(0.0, 1.0, 256, dtype=np.float32)[:, None], (1, 3))
    images = np.full((3, 1, 1, 3), 255, dtype=np.uint8)
    merged = merge_nonlinear(images, [0.5, 1.0, 2.0], response)
    np.testing.assert_allclose(merged, 1.0 / 0.5)


@pytest.mark.parametrize(
    ("images", "times", "field"),
    [
        (np.zeros((2, 4, 4, 3), np.uint8), [1.0, -1.0], "exposure_times"),
        (np.zeros((2, 4, 4, 3), np.uint8), [1.0], "exposure_times"),
        (np.zeros((2, 4, 4, 3), np.float32), [1.0, 2.0], "images"),
        (np.zeros((2, 4, 4), np.uint8), [1.0, 2.0], "images"),
    ],
)
def test_bad_input_names_the_field(images, times, field):
    with pytest.raises(InputError, match=field):
        calibrate_response(images, times)
    with pytest.raises(InputError, match=field):
        merge_nonlinear(images, times, np.ones((256, 3)))


def test_bad_response_is_refused():
    with pytest.raises(InputError, match="response"):
        linearize(np.zeros((2, 2, 3), np.uint8), np.ones((255, 3)))
    with pytest.raises(InputError, match="image"):
        linearize(np.zeros((2, 2, 3), np.int16), np.ones((256, 3)))


def test_the_noise_robust_merge_is_unbiased_where_noise_decides_the_dark_codes():
    # A gamma-2.2 sensor of 20000 e full well with Poisson shot noise and 3 e read noise, cut off at code 0:
    # four exposures see 1-2 electrons (codes 0-8), two see 100-200 and 5000-10000.
    rng = np.random.default_rng(5)
    gamma_, full_well = 2.2, 20000.0
    x = rng.uniform(0.4, 1.0, (200, 200, 3))
    times = np.array([1e-4] * 4 + [1e-2, 0.5])

    def expose(mean):
        electrons = rng.poisson(mean) + 3.0 * rng.standard_normal(mean.shape)
        return np.round(255 * np.clip(electrons / full_well, 0, 1) ** (1 / gamma_)).astype(np.uint8)

    images = np.stack([expose(x * t * full_well) for t in times])
    response = np.tile(((np.arange(256) / 128.0) ** gamma_)[:, None], (1, 3))
    truth = x / (128 / 255) ** gamma_
    merged = merge_nonlinear_hdr(images, times, response)
    error = merged.radiance / truth - 1.0
    # Unbiased within 5 standard errors of the mean (measured: 2e-6, standard error 4e-5) ...
    assert abs(error.mean()) < 5 * error.std() / np.sqrt(error.size)
    # ... where the hat weight of a sample's own code favours the dark samples that noise pushed up.
    assert (merge_nonlinear(images, times, response) / truth - 1.0).mean() > 0.05
    # The variance counts the rounding only: below the shot noise, never above the total spread.
    assert np.all(np.sqrt(merged.variance) / truth < error.std())
    assert not merged.clipped.any() and not merged.underexposed.any()


def test_the_noise_robust_merge_flags_clipped_and_dark_pixels():
    response = np.tile(np.linspace(0.0, 2.0, 256)[:, None], (1, 3))
    images = np.zeros((3, 1, 2, 3), dtype=np.uint8)
    images[:, 0, 0] = 255
    merged = merge_nonlinear_hdr(images, [0.5, 1.0, 2.0], response)
    assert merged.clipped[0, 0].all() and np.isinf(merged.variance[0, 0]).all()
    np.testing.assert_allclose(merged.radiance[0, 0], 2.0 / 0.5)
    assert merged.underexposed[0, 1].all() and not merged.clipped[0, 1].any()


def test_linearity_per_code_is_zero_for_the_true_response_of_a_noiseless_sweep(camera):
    _, images, log_inv, _ = camera
    true = np.tile(np.exp(log_inv - log_inv[128])[:, None], (1, 3))
    deviation = linearity_per_code(images, TIMES, true)
    assert deviation.shape == (256,) and np.isnan(deviation[[0, 255]]).all()
    # Each sample is off by the rounding of its code, half a bin hb(z) at most, and the merged radiance
    # it is compared with by much less (a weighted mean over codes): within hb(z) (measured: 0.56 of it).
    codes = np.arange(256)[CHECKED]
    seen = codes[np.isfinite(deviation[CHECKED])]
    assert seen.size > 200
    assert np.all(np.abs(np.log1p(deviation[seen])) <= _half_bin(log_inv)[seen])
