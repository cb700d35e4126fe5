"""``EnvironmentMap.fisheye_radiance`` remembers resamplings across map objects; nothing stale leaks in."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualstage.instrument.environment import EnvironmentMap
from dualstage.processing import envmap
from dualstage.processing.fisheye import FisheyeCalibration
from dualstage.processing.rotation import euler_to_matrix

CALIB = FisheyeCalibration(width=24, height=24, cx=11.5, cy=11.5, radius=11.0)


@pytest.fixture
def image() -> np.ndarray:
    rng = np.random.default_rng(7)
    return rng.uniform(0.1, 2.0, (8, 16, 3))


def test_the_same_pose_is_resampled_once_and_read_only(image) -> None:
    env = EnvironmentMap(image, "latlong")
    first = env.fisheye_radiance(CALIB)
    again = EnvironmentMap(env.image, "latlong").fisheye_radiance(CALIB)  # another object, same map
    assert again is first
    assert not first.flags.writeable
    turn = euler_to_matrix(math.radians(40.0))
    turned = env.rotated(turn).fisheye_radiance(CALIB)
    assert turned is not first
    np.testing.assert_allclose(
        turned, envmap.envmap_to_fisheye(image, "latlong", CALIB, rotation=turn), rtol=1e-12
    )


def test_changing_the_callers_array_afterwards_changes_nothing(image) -> None:
    env = EnvironmentMap(image, "latlong")
    before = env.fisheye_radiance(CALIB).copy()
    image *= 3.0  # the map kept its own copy
    assert not np.shares_memory(env.image, image)
    np.testing.assert_array_equal(env.fisheye_radiance(CALIB), before)
    tripled = EnvironmentMap(image, "latlong").fisheye_radiance(CALIB)  # a new map: resampled afresh
    np.testing.assert_allclose(tripled, 3.0 * before, rtol=1e-12)


def test_a_read_only_view_of_a_writeable_array_is_copied(image) -> None:
    view = image.view()
    view.flags.writeable = False
    env = EnvironmentMap(view, "latlong")
    assert not np.shares_memory(env.image, image)
