"""Seeds: the same seed gives the same frames, another seed other noise, and a resumed scan repeats itself."""

from __future__ import annotations

import numpy as np

from dualstage.plugins.virtual_stage.noise import quantile_table, standard_normal

from .conftest import SMALL_CAMERA

POINTS = [(0, 0), (3000, -2000), (-4000, 1000)]


def _scan(make_stage, seed: int, points=POINTS) -> list[np.ndarray]:
    instrument, _ = make_stage({"seed": seed, "camera": SMALL_CAMERA, "galvo": {"jitter_units": 0.5}})
    instrument.laser.set_enabled(True)
    frames = []
    for x, y in points:
        instrument.galvo.move(x, y)
        instrument.galvo.wait_settled()
        for t in (1e-3, 8e-3):
            instrument.camera.set_exposure(t)
            frames.append(instrument.camera.grab().image)
    return frames


def test_same_seed_same_frames_other_seed_other_noise(make_stage) -> None:
    a, b, c = _scan(make_stage, 5), _scan(make_stage, 5), _scan(make_stage, 6)
    for fa, fb, fc in zip(a, b, c, strict=True):
        np.testing.assert_array_equal(fa, fb)
        assert np.count_nonzero(fa != fc) > 0.3 * fa.size


def test_a_scan_resumed_from_its_middle_records_the_same_frames(make_stage) -> None:
    whole = _scan(make_stage, 9)
    resumed = _scan(make_stage, 9, points=POINTS[1:])  # a fresh process starting at the second point
    for fw, fr in zip(whole[2:], resumed, strict=True):
        np.testing.assert_array_equal(fw, fr)


def test_fast_normal_samples_are_standard_normal() -> None:
    table = quantile_table().astype(np.float64)
    assert abs(table.mean()) < 1e-9 and abs(np.mean(table**2) - 1) < 1e-6
    z = standard_normal(np.random.default_rng(3), (2_000_000,)).astype(np.float64)
    n = z.size
    assert abs(z.mean()) < 4 / np.sqrt(n)
    assert abs(z.var() - 1) < 4 * np.sqrt(2 / n)
    assert abs(np.mean(z**4) - 3) < 4 * np.sqrt(96 / n)  # the 4th moment's sampling sd is sqrt(96 / n)
    # Tail mass beyond 2 sigma as for the normal (4.55 %), within 4 binomial sigmas.
    p = np.mean(np.abs(z) > 2)
    assert abs(p - 0.0455) < 4 * np.sqrt(0.0455 * 0.9545 / n)


def test_passes_and_repeats_draw_new_noise_but_resume_repeats_them(make_stage) -> None:
    def passes(first_pass: int) -> list[np.ndarray]:
        instrument, _ = make_stage({"seed": 4, "camera": SMALL_CAMERA, "galvo": {"jitter_units": 0.5}})
        instrument.laser.set_enabled(True)
        frames = []
        for t in (2e-3, 8e-3)[first_pass:]:  # one full pass per exposure, as in the paper
            instrument.camera.set_exposure(t)
            for x, y in POINTS:
                instrument.galvo.move(x, y)
                instrument.galvo.wait_settled()
                frames.extend(instrument.camera.grab().image for _ in range(2))  # two frames per visit
        return frames

    whole, resumed = passes(0), passes(1)
    half = len(whole) // 2
    for fw, fr in zip(whole[half:], resumed, strict=True):
        np.testing.assert_array_equal(fw, fr)
    # The second frame of a visit has its own noise.
    assert np.count_nonzero(whole[0] != whole[1]) > 0.3 * whole[0].size
