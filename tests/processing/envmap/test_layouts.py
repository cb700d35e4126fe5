"""Layouts against the conventions of docs/environment-maps.md (the design's "Frames and conventions")."""

import math

import numpy as np
import pytest

from dualstage.processing import envmap
from dualstage.processing.envmap import layouts

SHAPES = {
    "latlong": (64, 128),
    "angular": (96, 96),
    "mirrorball": (96, 96),
    "cube": (48, 64),
    "cube-vertical": (64, 48),
}


def random_directions(n, seed=0):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@pytest.mark.parametrize("layout", layouts.LAYOUTS)
def test_direction_pixel_direction_round_trip(layout):
    shape = SHAPES[layout]
    d = random_directions(5000)
    if layout == "mirrorball":  # the rim is the single direction -y: stay off it
        d = d[d[:, 1] > -0.99]
    if layout == "angular":  # likewise +y
        d = d[d[:, 1] < 0.99]
    rows, cols = envmap.direction_to_pixel(layout, shape, d)
    back = envmap.pixel_to_direction(layout, shape, rows, cols)
    np.testing.assert_allclose(back, d, atol=1e-9)


@pytest.mark.parametrize("layout", layouts.LAYOUTS)
def test_pixel_direction_pixel_round_trip_at_centres(layout):
    shape = SHAPES[layout]
    rows, cols = layouts.pixel_centres(shape)
    ok = envmap.valid_mask(layout, shape)
    d = envmap.direction_map(layout, shape)[ok]
    r2, c2 = envmap.direction_to_pixel(layout, shape, d)
    np.testing.assert_allclose(r2, rows[ok], atol=1e-7)
    np.testing.assert_allclose(c2, cols[ok], atol=1e-7)


@pytest.mark.parametrize("layout", layouts.LAYOUTS)
def test_solid_angles_sum_to_four_pi(layout):
    # Exact for lat-long and cubes; the disk layouts integrate rim pixels with 8 x 8 points, whose
    # area error is a fraction of a rim pixel per rim pixel: well under 0.5 % at 96 pixels.
    total = envmap.solid_angle_map(layout, SHAPES[layout]).sum()
    assert total == pytest.approx(4 * math.pi, rel=5e-3)


@pytest.mark.parametrize("layout", ["latlong", "cube"])
def test_exact_solid_angles_match_the_density(layout):
    shape = SHAPES[layout]
    rows, cols = layouts.pixel_centres(shape)
    dens = envmap.solid_angle_density(layout, shape, rows, cols)
    exact = envmap.solid_angle_map(layout, shape)
    ok = exact > 0
    # Midpoint rule: relative error ~ (h^2 / 24) (f_ss + f_tt) / f; for the cube's (1 + s^2 + t^2)^-1.5 with
    # h = 2/16 that is up to ~ (1/64) / 24 * 6 = 0.4 %; lat-long rows are far finer.
    np.testing.assert_allclose(dens[ok], exact[ok], rtol=5e-3)


def test_valid_masks_cover_the_disk_and_the_cross():
    for layout in ("angular", "mirrorball"):
        mask = envmap.valid_mask(layout, (96, 96))
        assert mask.sum() == pytest.approx(math.pi / 4 * 96 * 96, rel=0.02)
        assert not mask[0, 0] and mask[48, 48]
    cross = envmap.valid_mask("cube", (48, 64))
    assert cross.sum() == 6 * 16 * 16
    assert not cross[0, 0] and cross[0, 16] and cross[20, 0] and cross[20, 63] and not cross[40, 63]
    vertical = envmap.valid_mask("cube-vertical", (64, 48))
    assert vertical.sum() == 6 * 16 * 16 and vertical[60, 20] and not vertical[60, 0]


def test_latlong_named_directions():
    shape = (64, 128)
    named = {(32, 32): (1, 0, 0), (32, 0): (0, 1, 0), (32, 64): (0, -1, 0), (32, 96): (-1, 0, 0)}
    for (row, col), expect in named.items():
        np.testing.assert_allclose(envmap.pixel_to_direction("latlong", shape, row, col), expect, atol=1e-12)
    np.testing.assert_allclose(envmap.pixel_to_direction("latlong", shape, 0, 10), (0, 0, 1), atol=1e-12)
    np.testing.assert_allclose(envmap.pixel_to_direction("latlong", shape, 64, 10), (0, 0, -1), atol=1e-12)


def test_angular_named_directions():
    shape = (96, 96)
    centre = envmap.pixel_to_direction("angular", shape, 48, 48)
    np.testing.assert_allclose(centre, (0, -1, 0), atol=1e-12)
    # half way to the right rim: 90 degrees from forward, toward image right = -x
    np.testing.assert_allclose(envmap.pixel_to_direction("angular", shape, 48, 72), (-1, 0, 0), atol=1e-12)
    np.testing.assert_allclose(envmap.pixel_to_direction("angular", shape, 24, 48), (0, 0, 1), atol=1e-12)
    rim = envmap.pixel_to_direction("angular", shape, 48, 96)
    np.testing.assert_allclose(rim, (0, 1, 0), atol=1e-12)


def test_mirrorball_named_directions():
    shape = (96, 96)
    np.testing.assert_allclose(envmap.pixel_to_direction("mirrorball", shape, 48, 48), (0, 1, 0), atol=1e-12)
    # a = 0.5: normal (-0.5, sqrt(0.75), 0), reflection 2 n_y n - y
    n = np.array([-0.5, math.sqrt(0.75), 0.0])
    expect = 2 * n[1] * n - np.array([0, 1, 0])
    np.testing.assert_allclose(envmap.pixel_to_direction("mirrorball", shape, 48, 72), expect, atol=1e-12)
    assert expect[0] < 0  # image right sees -x
    up = envmap.pixel_to_direction("mirrorball", shape, 24, 48)
    assert up[2] > 0.8
    np.testing.assert_allclose(envmap.pixel_to_direction("mirrorball", shape, 48, 96), (0, -1, 0), atol=1e-12)


@pytest.mark.parametrize(
    ("layout", "block", "axis"),
    [
        ("cube", (1, 0), (1, 0, 0)),
        ("cube", (1, 1), (0, -1, 0)),
        ("cube", (1, 2), (-1, 0, 0)),
        ("cube", (1, 3), (0, 1, 0)),
        ("cube", (0, 1), (0, 0, 1)),
        ("cube", (2, 1), (0, 0, -1)),
        ("cube-vertical", (3, 1), (0, 1, 0)),
        ("cube-vertical", (0, 1), (0, 0, 1)),
    ],
)
def test_cube_face_centres_and_handedness(layout, block, axis):
    shape = SHAPES[layout]
    n = 16
    r0, c0 = block[0] * n + n / 2, block[1] * n + n / 2
    centre = envmap.pixel_to_direction(layout, shape, r0, c0)
    np.testing.assert_allclose(centre, axis, atol=1e-12)
    # Seen from inside, unmirrored: image right x image up = toward the viewer = -axis.
    h = 1e-4
    right = envmap.pixel_to_direction(layout, shape, r0, c0 + h) - centre
    up = envmap.pixel_to_direction(layout, shape, r0 - h, c0) - centre
    normal = np.cross(right, up)
    np.testing.assert_allclose(normal / np.linalg.norm(normal), -np.asarray(axis, float), atol=1e-4)


@pytest.mark.parametrize("layout", ["cube", "cube-vertical"])
def test_cube_faces_meet_where_the_cross_joins_them(layout):
    # Across every boundary between two faces in the image, the directions are continuous.
    shape = SHAPES[layout]
    ok = envmap.valid_mask(layout, shape)
    d = envmap.direction_map(layout, shape)
    step = 2.5 * math.radians(90) / 16  # two neighbouring pixels are at most ~1.4 pixel pitch apart
    pairs = [(d[:, :-1], d[:, 1:], ok[:, :-1] & ok[:, 1:]), (d[:-1], d[1:], ok[:-1] & ok[1:])]
    for a, b, both in pairs:
        angle = np.arccos(np.clip(np.sum(a * b, axis=-1), -1, 1))[both]
        assert angle.max() < step


def test_latlong_is_unmirrored_seen_from_inside():
    shape = (64, 128)
    centre = envmap.pixel_to_direction("latlong", shape, 32, 64)
    right = envmap.pixel_to_direction("latlong", shape, 32, 64 + 1e-4) - centre
    up = envmap.pixel_to_direction("latlong", shape, 32 - 1e-4, 64) - centre
    normal = np.cross(right, up)
    np.testing.assert_allclose(normal / np.linalg.norm(normal), -centre, atol=1e-4)


def test_infer_layout_from_shape():
    assert envmap.infer_layout((64, 128, 3)) == "latlong"
    assert envmap.infer_layout((48, 64, 3)) == "cube"
    assert envmap.infer_layout((64, 48, 3)) == "cube-vertical"
    with pytest.raises(envmap.layouts.InputError, match="angular map or a mirror ball"):
        envmap.infer_layout((64, 64, 3))
    with pytest.raises(ValueError, match="cannot tell"):
        envmap.infer_layout((50, 70, 3))
    with pytest.raises(ValueError, match="unknown environment-map layout"):
        envmap.layout_shape("sphere", 10)
