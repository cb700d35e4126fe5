"""HDR merge of linear raw brackets against a simulated sensor: Poisson shot noise, Gaussian read noise."""

import itertools
import math

import numpy as np
import pytest

from dualstage.processing.errors import InputError
from dualstage.processing.hdr import QUANTISATION_VARIANCE, merge_linear

# A 12-bit sensor: black 64 DN, clip at 4095, 2 e-/DN (full well ~8000 e-), 2 DN read noise.
BLACK, SAT, GAIN, READ = 64.0, 4095.0, 2.0, 2.0
TIMES = 1e-3 * 4.0 ** np.arange(4)  # 1, 4, 16, 64 ms: 64x in exposure
HEADROOM = 4.0
SENSOR = {"black_level": BLACK, "saturation": SAT, "gain": GAIN, "read_noise": READ}


def _expose(x, rng, times=TIMES):
    """Raw frames (K, ...) uint16 of radiance ``x`` DN/s: Poisson electrons, read noise, rounding, clip."""
    frames = []
    for t in times:
        electrons = rng.poisson(x * t * GAIN)
        dn = BLACK + electrons / GAIN + rng.normal(0.0, READ, x.shape)
        frames.append(np.clip(np.round(dn), 0, SAT))
    return np.stack(frames).astype(np.uint16)


def _model_variance(x, *, weights=None):
    """Variance of the ideal ML merge at the TRUE radiance x, from the noise model alone.

    Uses the exposures whose mean sits more than HEADROOM standard deviations below the clip (the merge's
    documented selection rule). With ``weights="equal"`` it is the variance of the plain average of those.
    """
    s2 = READ**2 + QUANTISATION_VARIANCE
    inv_sum = np.zeros_like(x)
    var_sum = np.zeros_like(x)
    count = np.zeros_like(x)
    for t in TIMES:
        var_dn = x * t / GAIN + s2
        keep = x * t + HEADROOM * np.sqrt(var_dn) < SAT - BLACK
        inv_sum += keep * t * t / var_dn
        var_sum += keep * var_dn / (t * t)
        count += keep
    if weights == "equal":
        return var_sum / count**2
    return 1.0 / inv_sum


@pytest.fixture(scope="module")
def wide_scene():
    # 6 decades, log-uniform: from 0.2 DN in the longest exposure to near the clip in the shortest.
    rng = np.random.default_rng(20100613)
    x = np.exp(rng.uniform(math.log(3.0), math.log(3.5e6), (400, 1000)))
    raw = _expose(x, rng)
    return x, raw, merge_linear(raw, TIMES, **SENSOR, headroom_sigma=HEADROOM)


def _decades(x):
    edges = np.logspace(math.log10(3.0), math.log10(3.5e6), 13)
    return [(x >= a) & (x < b) for a, b in itertools.pairwise(edges)]


def test_merge_is_unbiased_and_its_error_matches_the_predicted_sigma_in_every_half_decade(wide_scene):
    x, _, merged = wide_scene
    assert not merged.clipped.any()
    z = (merged.radiance.astype(np.float64) - x) / np.sqrt(_model_variance(x))
    for sel in _decades(x):
        m = int(sel.sum())
        zs = z[sel]
        # Mean of m unit-variance errors: standard error 1/sqrt(m); 5 sigma keeps 12 bins from false alarms.
        assert abs(zs.mean()) < 5.0 / math.sqrt(m), f"bias {zs.mean():+.4f} sigma over {m} px"
        # Chi-square per degree of freedom: its standard error is sqrt(var(z^2) / m) (2/m for a Gaussian;
        # the sample's own var(z^2) covers the Poisson tails at low counts).
        chi2 = float(np.mean(zs**2))
        assert abs(chi2 - 1.0) < 5.0 * math.sqrt(np.var(zs**2) / m), f"chi2/dof {chi2:.4f} over {m} px"


def test_returned_variance_is_the_model_variance(wide_scene):
    x, _, merged = wide_scene
    ratio = merged.variance.astype(np.float64) / _model_variance(x)
    for sel in _decades(x):
        # The variance is evaluated at the estimate, a monotone function of it, so its median sits at the
        # truth's variance; what is left is the median's sampling error and the Poisson skew, both well
        # under 1 %.
        assert np.median(ratio[sel]) == pytest.approx(1.0, abs=0.01)


def test_ml_weighting_beats_plain_averaging_of_the_unclipped_samples(wide_scene):
    x, raw, merged = wide_scene
    y = (raw.astype(np.float64) - BLACK) / TIMES[:, None, None]
    usable = raw < SAT
    plain = (y * usable).sum(axis=0) / usable.sum(axis=0)
    # 30-3000 DN/s: read noise dominates the short exposures, so equal weights are far from optimal.
    sel = (x > 30) & (x < 3000)
    mse_ml = np.mean((merged.radiance[sel] - x[sel]) ** 2)
    mse_plain = np.mean((plain[sel] - x[sel]) ** 2)
    predicted = np.mean(_model_variance(x[sel])) / np.mean(_model_variance(x[sel], weights="equal"))
    assert mse_ml < mse_plain
    # Each MSE is an average of m squared errors; 10 % covers their sampling error (~1 % at m ~ 1e5).
    assert mse_ml / mse_plain == pytest.approx(predicted, rel=0.1)
    assert predicted < 0.05  # the bracket really is one where weighting matters


def test_pixels_clipped_in_every_exposure_are_flagged_with_their_lower_bound():
    rng = np.random.default_rng(3)
    x = np.array([[1e3, 5e6, 2e7], [3.0, 1e5, 1e9]])
    merged = merge_linear(_expose(x, rng), TIMES, **SENSOR)
    expected = np.array([[False, True, True], [False, False, True]])
    np.testing.assert_array_equal(merged.clipped, expected)
    np.testing.assert_allclose(merged.radiance[expected], (SAT - BLACK) / TIMES.min(), rtol=1e-6)
    assert np.all(np.isinf(merged.variance[expected]))
    assert np.all(np.isfinite(merged.variance[~expected]))
    assert not merged.underexposed[expected].any()


def test_underexposed_pixels_are_those_below_the_floor_in_every_exposure():
    rng = np.random.default_rng(4)
    x = np.full((50, 50), 0.0)
    x[:, 25:] = 1e4  # 640 DN in the longest exposure: far above a 3-sigma floor of ~6 DN
    merged = merge_linear(_expose(x, rng), TIMES, **SENSOR, floor_snr=3.0)
    # A dark pixel passes the floor by chance with probability ~1e-3 per exposure; allow a few in 1250.
    assert merged.underexposed[:, :25].mean() > 0.99
    assert not merged.underexposed[:, 25:].any()


def test_colour_frames_merge_per_channel_and_input_is_not_modified():
    rng = np.random.default_rng(5)
    x = np.stack([np.full((8, 8), v) for v in (50.0, 5e3, 5e5)], axis=-1)
    raw = _expose(x, rng)
    before = raw.copy()
    merged = merge_linear(raw, TIMES, **SENSOR)
    np.testing.assert_array_equal(raw, before)
    assert merged.radiance.shape == (8, 8, 3)
    assert merged.radiance.dtype == np.float32
    tol = 6 * np.sqrt(_model_variance(x))
    assert np.all(np.abs(merged.radiance - x) < tol)


def test_a_single_exposure_is_just_scaled():
    raw = np.array([[[164.0, 1064.0]]])
    merged = merge_linear(raw, [0.5], **SENSOR)
    np.testing.assert_allclose(merged.radiance, [[200.0, 2000.0]])


@pytest.mark.parametrize(
    ("frames", "times", "field"),
    [
        (np.zeros((2, 4, 4)), [1.0, -1.0], "exposure_times"),
        (np.zeros((2, 4, 4)), [1.0, np.nan], "exposure_times"),
        (np.zeros((2, 4, 4)), [1.0, 0.0], "exposure_times"),
        (np.zeros((2, 4, 4)), [1.0, 2.0, 3.0], "exposure_times"),
        (np.zeros((0, 4, 4)), [], "frames"),
        (np.full((1, 4, 4), np.nan), [1.0], "frames"),
        (np.zeros((4, 4)), [1.0], "frames"),
        (np.zeros((1, 4, 4), dtype=bool), [1.0], "frames"),
    ],
)
def test_bad_input_names_the_field(frames, times, field):
    with pytest.raises(InputError, match=field):
        merge_linear(frames, times, **SENSOR)


@pytest.mark.parametrize(
    ("option", "value"),
    [("saturation", 10.0), ("gain", 0.0), ("read_noise", -1.0), ("black_level", math.inf)],
)
def test_bad_sensor_options_name_the_option(option, value):
    with pytest.raises(InputError, match=option):
        merge_linear(np.zeros((1, 2, 2)), [1.0], **{**SENSOR, option: value})
