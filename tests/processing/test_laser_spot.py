"""The laser spot finder against spots of known position: synthetic frames and the virtual stage's truth."""

import math

import numpy as np
import pytest
from scipy.special import erf

from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage
from dualstage.plugins.virtual_stage.true_calibration import calibration_for
from dualstage.processing import fisheye
from dualstage.processing.errors import InputError
from dualstage.processing.fisheye import FisheyeCalibration, Port
from dualstage.processing.laser_frame import TwoMirrorScanner
from dualstage.processing.laser_frame_fit import angles_deg, predicted_wall_points
from dualstage.processing.laser_spot import find_laser_spot

SIZE = 96
READ_NOISE_E = 3.0


@pytest.fixture
def make_empty_stage():
    """``make(overrides)`` -> (connected empty-sphere virtual stage, its true calibration dict)."""
    built = []

    def make(overrides):
        instrument = build_virtual_stage(stage_config({"scene": "empty", **overrides}))
        instrument.connect()
        built.append(instrument)
        return instrument, calibration_for(instrument)

    yield make
    for instrument in built:
        instrument.close()


def true_fisheye(calibration):
    """The virtual stage's true fisheye from its calibration file contents."""
    fc = calibration["fisheye"]
    return FisheyeCalibration(
        width=fc["width"],
        height=fc["height"],
        cx=fc["cx"],
        cy=fc["cy"],
        radius=fc["radius"],
        roll=math.radians(fc["roll_deg"]),
        radial=tuple(fc["radial"]),
    )


def circle(size=SIZE, radius=44.0):
    rows, cols = np.mgrid[0:size, 0:size] + 0.5
    return np.hypot(rows - size / 2, cols - size / 2) < radius


def spot(row, col, sigma, electrons, *, size=SIZE):
    """Expected electrons per pixel of a pixel-integrated Gaussian spot centred at (row, col)."""
    edges = np.arange(size + 1)
    s = sigma * math.sqrt(2.0)
    wr = np.diff(0.5 * erf((edges - row) / s))
    wc = np.diff(0.5 * erf((edges - col) / s))
    return electrons * np.outer(wr, wc)


def exposed(mean, rng):
    """Shot and read noise, rounded to whole electrons (the sensor's digital numbers)."""
    return np.round(rng.poisson(mean) + rng.normal(0.0, READ_NOISE_E, mean.shape))


def expected_centroid_sigma(sigma, electrons, floor, margin=2):
    """Per-axis rms centroid error: shot noise of the spot plus the noise of the window's floor."""
    shot = math.sqrt(sigma**2 + 1 / 12) / math.sqrt(electrons)
    half = math.ceil(2.2 * sigma) + margin  # the support reaches ~2.1 sigma at a 10 % threshold
    offsets = np.arange(-half, half + 1)
    spread = math.sqrt(len(offsets) * np.sum(offsets**2.0))  # sqrt(sum over the window of x^2)
    return math.hypot(shot, math.sqrt(floor + READ_NOISE_E**2) * spread / electrons)


@pytest.mark.parametrize(
    ("sigma", "electrons", "floor"), [(0.5, 2e4, 0.0), (1.0, 5e4, 20.0), (2.0, 2e5, 50.0), (0.8, 500, 20.0)]
)
def test_centroid_of_noisy_spots_is_within_the_photon_noise(sigma, electrons, floor):
    rng = np.random.default_rng(1)
    valid = circle()
    errors = []
    for _ in range(40):
        row, col = rng.uniform(35, 60, 2)
        image = exposed(spot(row, col, sigma, electrons) + floor, rng)
        fit = find_laser_spot(image, valid=valid)
        assert fit is not None and fit.quality == "good"
        errors.append((fit.row - row, fit.col - col))
        assert fit.floor == pytest.approx(floor, abs=1.0)
    e = np.asarray(errors)
    expected = expected_centroid_sigma(sigma, electrons, floor)
    # 40 spots estimate an rms to ~11 %; the pixel-sampling bias is < 0.0023 px (module docstring).
    assert np.sqrt(np.mean(e**2, axis=0)).max() < 1.4 * expected + 0.0023
    assert np.abs(e.mean(axis=0)).max() < 3 * expected / math.sqrt(40) + 0.0023


def test_centroid_of_a_noiseless_spot_has_only_the_sampling_bias():
    valid = circle()
    for row, col in [(48.0, 48.0), (47.3, 50.81), (52.5, 41.25)]:
        fit = find_laser_spot(spot(row, col, 0.5, 1e4), valid=valid)
        assert fit is not None
        assert fit.row == pytest.approx(row, abs=0.0023)
        assert fit.col == pytest.approx(col, abs=0.0023)
        assert fit.total == pytest.approx(1e4, rel=1e-3)
        assert fit.pixels >= 1


def test_colour_channels_are_summed_and_background_is_subtracted():
    rng = np.random.default_rng(2)
    mono = spot(40.2, 51.7, 0.7, 3e4)
    ambient = rng.uniform(0, 200, (SIZE, SIZE))  # a lamp's gradient and hot pixels in every frame
    ambient[30, 30] = 5e4
    image = np.stack([0.3 * mono, 0.4 * mono, 0.3 * mono], axis=-1) + ambient[:, :, None]
    fit = find_laser_spot(image, valid=circle(), background=np.repeat(ambient[:, :, None], 3, axis=2))
    assert fit is not None
    assert (fit.row, fit.col) == pytest.approx((40.2, 51.7), abs=0.003)


def test_no_spot_when_the_beam_is_blocked():
    rng = np.random.default_rng(3)
    dark = exposed(np.full((SIZE, SIZE), 10.0), rng)
    assert find_laser_spot(dark, valid=circle()) is None


@pytest.mark.parametrize(("row", "col"), [(48.0, 4.5), (48.0, 91.6), (6.2, 48.0)])
def test_no_spot_where_it_meets_the_rim(row, col):
    # The spot is bright and whole in the frame, but part of it lies outside the image circle.
    assert find_laser_spot(spot(row, col, 0.6, 1e4), valid=circle()) is None


def test_no_spot_beside_a_masked_port():
    valid = circle()
    valid[40:46, 52:60] = False
    assert find_laser_spot(spot(44.0, 50.6, 0.6, 1e4), valid=valid) is None
    assert find_laser_spot(spot(44.0, 48.0, 0.6, 1e4), valid=valid) is not None


def test_saturation_flags_a_clipped_core_and_rejects_a_large_one():
    valid = circle()
    core = np.minimum(spot(48.3, 47.6, 0.5, 1.2e4), 4000.0)  # the brightest pixel or two clip
    fit = find_laser_spot(core, valid=valid, saturation=4000.0)
    assert fit is not None and fit.quality == "clipped" and 1 <= fit.saturated <= 4
    wide = np.minimum(spot(48.3, 47.6, 2.0, 2e6), 4000.0)
    assert find_laser_spot(wide, valid=valid, saturation=4000.0) is None


def test_unclipped_channels_give_the_centroid_when_one_clips():
    mono = spot(45.7, 50.2, 0.5, 2e4)
    image = np.minimum(np.stack([0.3 * mono, 0.6 * mono, 0.1 * mono], axis=-1), 3000.0)  # green clips
    fit = find_laser_spot(image, valid=circle(), saturation=3000.0)
    assert fit is not None and fit.quality == "good" and fit.saturated >= 1
    assert (fit.row, fit.col) == pytest.approx((45.7, 50.2), abs=0.0023)


def test_two_spots_are_ambiguous():
    image = spot(40.0, 40.0, 0.6, 1e4) + spot(55.0, 58.0, 0.6, 3e3)  # a reflection
    assert find_laser_spot(image, valid=circle()) is None
    faint = spot(40.0, 40.0, 0.6, 1e4) + spot(55.0, 58.0, 0.6, 1e2)
    assert find_laser_spot(faint, valid=circle()) is not None


def test_bad_inputs_are_refused():
    with pytest.raises(InputError, match="shape"):
        find_laser_spot(np.zeros((4, 5, 2)), valid=np.ones((4, 5), bool))
    with pytest.raises(InputError, match="valid must have shape"):
        find_laser_spot(np.zeros((4, 5)), valid=np.ones((5, 4), bool))
    with pytest.raises(InputError, match="threshold"):
        find_laser_spot(np.zeros((4, 5)), valid=np.ones((4, 5), bool), threshold=1.5)
    with pytest.raises(InputError, match="no pixels"):
        find_laser_spot(np.zeros((4, 5)), valid=np.zeros((4, 5), bool))


def test_virtual_stage_spots_lie_where_the_true_rays_meet_the_wall(make_empty_stage):
    """The figure the laser-frame tests' spot noise rests on: centroids vs the truth, in px and degrees."""
    instrument, calibration = make_empty_stage({"galvo": {"jitter_units": 0.0}})
    cam = calibration["camera"]
    calib = true_fisheye(calibration)
    ports = [
        Port(p["name"], tuple(p["direction"]), math.radians(p["half_angle_deg"]))
        for p in calibration["sphere"]["ports"]
    ]
    valid = fisheye.valid_mask(calib) & ~fisheye.port_mask(calib, ports)
    truth = TwoMirrorScanner.from_dict(calibration["laser_frame"])
    instrument.laser.set_enabled(True)
    instrument.camera.set_exposure(3e-7)  # peak ~1500 of 4031 DN per channel: no clipping
    grid = np.linspace(-16000, 16000, 9)
    commands = np.array([(x, y) for y in grid for x in grid])
    found, pixel_errors = [], []
    for x, y in commands:
        instrument.galvo.move(int(x), int(y))
        instrument.galvo.wait_settled()
        image = instrument.camera.grab().image.astype(np.float64) - cam["black_level_dn"]
        fit = find_laser_spot(image, valid=valid, saturation=cam["saturation_dn"] - cam["black_level_dn"])
        assert fit is not None and fit.quality == "good"
        found.append((fit.row, fit.col))
        rows, cols = fisheye.direction_to_pixel(calib, predicted_wall_points(truth, np.array([[x, y]])))
        pixel_errors.append((fit.row - rows[0], fit.col - cols[0]))
    e = np.asarray(pixel_errors)
    # Budget per axis: photon noise of ~6e4 electrons (0.0024 px), sampling bias of the 0.5 px blur
    # (0.0023 px) and the solid-angle/vignetting weights (0.003 px): 0.0045 px in quadrature.
    assert np.sqrt(np.mean(e**2, axis=0)).max() < 0.0045
    f = np.asarray(found)
    angle = angles_deg(
        fisheye.pixel_to_direction(calib, f[:, 0], f[:, 1]), predicted_wall_points(truth, commands)
    )
    # At most ~0.95 degrees of sphere per pixel: 0.0045 px per axis is <= 0.0043 degrees per axis,
    # so the 0.0075 degrees per axis the laser-frame tests inject is a margin of 1.7x on this bound.
    assert np.sqrt(np.mean(angle**2)) / math.sqrt(2) < 0.0043


def test_virtual_stage_beam_that_misses_the_port_leaves_no_spot(make_empty_stage):
    # Half a radius outside the port, the galvo's 22-degree throw at x = 30000 sends the beam past it.
    instrument, calibration = make_empty_stage({"galvo": {"standoff": 0.5}})
    valid = fisheye.valid_mask(true_fisheye(calibration))
    instrument.laser.set_enabled(True)
    instrument.camera.set_exposure(3e-7)
    found = []
    for x in (0, 30000):
        instrument.galvo.move(x, 0)
        instrument.galvo.wait_settled()
        image = instrument.camera.grab().image.astype(np.float64) - calibration["camera"]["black_level_dn"]
        found.append(find_laser_spot(image, valid=valid))
    assert found[0] is not None and found[1] is None
