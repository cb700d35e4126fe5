"""The analytic ball fields conserve energy: under uniform white light they return their albedo."""

import math

import numpy as np
import pytest

from dualstage.processing import analytic_scenes, fisheye
from dualstage.processing.errors import InputError

CALIB = fisheye.FisheyeCalibration.centred(64)
OMEGA = fisheye.solid_angle_map(CALIB).reshape(-1)
ALBEDO = (0.8, 0.5, 0.2)


def _relight_white(field):
    return (field * OMEGA[None, :, None]).sum(axis=1)


def test_diffuse_ball_under_white_light_returns_its_albedo():
    field = analytic_scenes.ball_field(CALIB, size=16, material="diffuse", albedo=ALBEDO)
    _, _, hits = analytic_scenes.ball_view(16, ball_radius=0.45)
    relit = _relight_white(field)
    # Cosine-weighted hemisphere integral is pi; the midpoint rule over 64 px texels (about 3 deg wide)
    # errs O(h^2) ~ 1e-3 at the clipped cosine's kink.
    np.testing.assert_allclose(relit[hits.reshape(-1)], np.tile(ALBEDO, (hits.sum(), 1)), rtol=1e-3)
    np.testing.assert_allclose(relit[~hits.reshape(-1)], 1.0, rtol=1e-6)


def test_mirror_ball_reflects_the_direction_the_law_of_reflection_gives():
    field = analytic_scenes.ball_field(CALIB, size=16, material="mirror", albedo=ALBEDO)
    _, normal, hits = analytic_scenes.ball_view(16, ball_radius=0.45)
    relit = _relight_white(field)[hits.reshape(-1)]
    np.testing.assert_allclose(relit, np.tile(ALBEDO, (hits.sum(), 1)), rtol=1e-6)
    # Each hit pixel's spot sits where the law of reflection sends the view ray (+x). The spot's mean
    # direction is a bilinear blend of four texel centres of a smooth map, so it errs to second order in
    # the texel size h (about 5 deg = 0.087 rad at 64 px): h^2 ~ 0.4 deg.
    dirs = np.nan_to_num(fisheye.direction_map(CALIB)).reshape(-1, 3)
    view = np.array([1.0, 0.0, 0.0])
    for p in np.flatnonzero(hits.reshape(-1)):
        n = normal.reshape(-1, 3)[p]
        expected = 2 * np.dot(n, view) * n - view
        if expected[2] > 0.7:  # near the zenith the fisheye texels stretch; skip the camera port region
            continue
        mean_dir = (field[p, :, 0] * OMEGA) @ dirs
        cos = np.dot(mean_dir / np.linalg.norm(mean_dir), expected)
        assert math.degrees(math.acos(min(cos, 1.0))) < 0.4


def test_scan_orientation_row_zero_is_up_and_columns_run_toward_plus_y():
    wall, _, _ = analytic_scenes.ball_view(8, ball_radius=0.3)
    assert wall[0, 4, 2] > 0 > wall[7, 4, 2]
    assert wall[4, 0, 1] < 0 < wall[4, 7, 1]
    np.testing.assert_allclose(np.linalg.norm(wall, axis=-1), 1.0)


def test_bad_arguments():
    with pytest.raises(InputError, match="material"):
        analytic_scenes.ball_field(CALIB, size=4, material="glass")
    with pytest.raises(InputError, match="albedo"):
        analytic_scenes.ball_field(CALIB, size=4, material="diffuse", albedo=(1.5, 0, 0))
    with pytest.raises(InputError, match="extent"):
        analytic_scenes.ball_view(4, ball_radius=0.3, extent=0.9)
