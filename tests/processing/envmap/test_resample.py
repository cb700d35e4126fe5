"""Resampling: energy of small suns at any rotation, uniform maps, no aliasing, conversions, rotations.

The resampler is linear and treats the three channels alike, so each test puts three different maps into
R, G and B and checks them from one resampling: that keeps the suite fast.
"""

import math

import numpy as np
import pytest

from dualstage.processing import envmap, fisheye
from dualstage.processing.envmap.domains import fisheye_domain
from dualstage.processing.envmap.resample import choose_supersample, gather_operator
from dualstage.processing.rotation import euler_to_matrix, quaternion_to_matrix

LATLONG = (512, 1024)


def random_unit(rng):
    d = rng.normal(size=3)
    return d / np.linalg.norm(d)


def energy(image, solid_angles):
    return (image * solid_angles[..., None]).sum(axis=(0, 1))


@pytest.fixture(scope="module")
def source_omega():
    return envmap.solid_angle_map("latlong", LATLONG)


@pytest.mark.parametrize(("size", "count", "seed"), [(128, 4, 1), (384, 2, 2)])
def test_sun_energy_and_uniformity_at_random_rotations(source_omega, size, count, seed):
    # R: a sun of 0.5 degree angular radius; G: a sun of 0.02 degree radius, far smaller than a fisheye
    # texel (1.3 deg at 128, 0.45 deg at 384) and than a source pixel (0.35 deg); B: uniform radiance 1.
    rng = np.random.default_rng(seed)
    calib = fisheye.FisheyeCalibration.centred(size)
    target_omega = fisheye.solid_angle_map(calib)
    valid = fisheye.valid_mask(calib)
    for _ in range(count):
        image = np.ones((*LATLONG, 3))
        image[..., 0] = envmap.disc_coverage(LATLONG, random_unit(rng), math.radians(0.5))
        image[..., 1] = envmap.disc_coverage(LATLONG, random_unit(rng), math.radians(0.02))
        rotation = quaternion_to_matrix(rng.normal(size=4))
        out = envmap.envmap_to_fisheye(image, "latlong", calib, rotation=rotation)
        assert out.shape == (size, size, 3)
        got, want = energy(out, target_omega), energy(image, source_omega)
        np.testing.assert_allclose(got[:2], want[:2], rtol=0.01)  # the 1 %
        # Uniform stays uniform: every texel inside the circle within 0.5 %.
        np.testing.assert_allclose(out[valid, 2], 1.0, rtol=5e-3)
        assert np.all(out[target_omega == 0] == 0)


@pytest.mark.parametrize("size", [128, 384])
def test_fine_patterns_come_out_as_their_mean_not_moire(source_omega, size):
    calib = fisheye.FisheyeCalibration.centred(size)
    valid = fisheye.valid_mask(calib)
    rows, cols = np.meshgrid(np.arange(LATLONG[0]), np.arange(LATLONG[1]), indexing="ij")
    image = np.empty((*LATLONG, 3))
    image[..., 0] = (rows + cols) % 2  # one-pixel checker, finer than any texel
    image[..., 1] = (cols // 1) % 2  # one-pixel vertical stripes
    image[..., 2] = 0.5
    out = envmap.envmap_to_fisheye(image, "latlong", calib, rotation=euler_to_matrix(0.3, 0.5, 0.2))
    s = choose_supersample(envmap.fisheye_domain(calib), source_omega)
    # Each texel averages S^2 sub-samples of the bilinearly reconstructed pattern, whose values have a
    # standard deviation of at most 0.5 / 3 (the checker's): independent samples would leave 1 / (6 S);
    # allow twice that. The pattern itself has standard deviation 0.5.
    bound = 2.0 / (6.0 * s)
    for ch in (0, 1):
        assert out[valid, ch].mean() == pytest.approx(0.5, abs=0.01)
        assert out[valid, ch].std() < bound


def smooth_map(shape, layout):
    d = envmap.direction_map(layout, shape)
    image = np.stack(
        [1.0 + 0.5 * d[..., 0], 1.0 + 0.5 * d[..., 2], 1.0 + 0.3 * d[..., 0] * d[..., 2]], axis=-1
    )
    return np.nan_to_num(image) * envmap.valid_mask(layout, shape)[..., None]


def test_latlong_to_angular_and_back_preserves_the_map_away_from_the_backward_pole():
    image = smooth_map((64, 128), "latlong")
    angular = envmap.resample(image, "latlong", "angular", size=128)
    back = envmap.resample(angular, "angular", "latlong", size=64)
    d = envmap.direction_map("latlong", (64, 128))
    # Singular points: the angular map's rim is the single direction +y (keep 30 degrees away), and the
    # lat-long's pole rows are slivers that the isotropic mip filter blurs over 2.8 degrees (keep 5 away).
    keep = (d[..., 1] < math.cos(math.radians(30))) & (np.abs(d[..., 2]) < math.cos(math.radians(5)))
    # The maps vary by at most 0.5 per radian; box filters of ~2 pixels (2.8 deg) blur a linear function
    # only through the sphere's curvature (~1e-3); sub-sampling noise adds a few 1e-3: 1 % is a bound.
    np.testing.assert_allclose(back[keep], image[keep], rtol=0.01)


@pytest.mark.parametrize("layout", ["angular", "mirrorball", "cube", "cube-vertical", "latlong"])
def test_conversions_keep_energy_and_directions(layout):
    rng = np.random.default_rng(5)
    shape = (128, 256)
    sun_dir = random_unit(rng)
    if layout == "mirrorball":  # the mirror ball's rim is -y: keep the test sun off it
        sun_dir = np.array([0.3, 0.2, 0.9]) / np.linalg.norm([0.3, 0.2, 0.9])
    image = np.ones((*shape, 3))
    image[..., 0] = envmap.disc_coverage(shape, sun_dir, math.radians(1.0))
    rotation = euler_to_matrix(0.7, -0.2, 0.4) if layout == "latlong" else None
    out = envmap.resample(image, "latlong", layout, size=96, rotation=rotation)
    omega = envmap.solid_angle_map(layout, out.shape)
    got = energy(out, omega)
    want = energy(image, envmap.solid_angle_map("latlong", shape))
    np.testing.assert_allclose(got[0], want[0], rtol=0.01)
    # The uniform channel: energy 4 pi to the target's own solid-angle quadrature (0.5 %).
    assert got[1] == pytest.approx(4 * math.pi, rel=5e-3)
    # The sun lands where it should: the energy-weighted mean direction of the target.
    d = np.nan_to_num(envmap.direction_map(layout, out.shape))
    centroid = (d * (out[..., 0] * omega)[..., None]).sum(axis=(0, 1))
    expect = sun_dir if rotation is None else rotation @ sun_dir
    assert np.degrees(np.arccos(np.clip(centroid @ expect / np.linalg.norm(centroid), -1, 1))) < 0.5


def test_yaw_of_90_degrees_moves_a_light_at_plus_x_to_plus_y():
    shape = (64, 128)
    image = np.zeros((*shape, 3))
    image[...] = envmap.disc_coverage(shape, np.array([1.0, 0.0, 0.0]), math.radians(3))[..., None]
    out = envmap.rotate_envmap(image, "latlong", euler_to_matrix(math.pi / 2))
    row, col = np.unravel_index(np.argmax(out[..., 0]), shape)
    d = envmap.pixel_to_direction("latlong", shape, row + 0.5, col + 0.5)
    assert d @ np.array([0.0, 1.0, 0.0]) > math.cos(math.radians(3))
    # And its energy stays.
    omega = envmap.solid_angle_map("latlong", shape)
    np.testing.assert_allclose(energy(out, omega), energy(image, omega), rtol=0.01)


def test_yaw_moves_the_light_ahead_of_an_angular_map_to_plus_x():
    # Yaw turns about +z; a light straight ahead (-y, the angular centre) moves to +x under yaw = +90 deg.
    shape = (64, 128)
    image = np.zeros((*shape, 3))
    image[...] = envmap.disc_coverage(shape, np.array([0.0, -1.0, 0.0]), math.radians(3))[..., None]
    out = envmap.resample(image, "latlong", "angular", size=64, rotation=euler_to_matrix(math.pi / 2))
    row, col = np.unravel_index(np.argmax(out[..., 0]), out.shape[:2])
    d = envmap.pixel_to_direction("angular", out.shape, row + 0.5, col + 0.5)
    assert d[0] > math.cos(math.radians(4))


def test_a_source_pixel_that_cannot_be_balanced_is_left_alone_and_the_rest_balance():
    # Off-centre by half a pixel, this 128 px fisheye reaches one pixel of the lat-long pole row only
    # through texels that carry less than its solid angle: its share stays 0.88 however large b grows.
    # Balancing used to scale it to b ~ 1e33 over all 400 steps (one texel of a uniform map came out 1.2).
    calib = fisheye.FisheyeCalibration(width=128, height=128, cx=63.5, cy=63.5, radius=63.0)
    domain = fisheye_domain(calib)
    s = choose_supersample(domain, envmap.solid_angle_map("latlong", LATLONG))
    op = gather_operator("latlong", LATLONG, domain, rotation=np.eye(3), supersample=s)
    a, b = op.balance()
    uniform = a[:, None] * op.apply(np.ones((*LATLONG, 3)) * b[..., None])
    np.testing.assert_allclose(uniform, 1.0, rtol=1e-12)  # every texel the circle touches, rim included
    # Every source pixel passes its energy on to the tolerance (0.5 %) but that one, left at b = 1.
    omega = op.source_solid_angles
    target = op.target_solid_angles * (omega.sum() / op.target_solid_angles.sum())
    passed = envmap.filtering.expand(op.pyramid, op.matrix.T @ (a * target))
    share = b * passed
    off = np.argwhere((omega > 0) & (passed > 0) & (np.abs(share - 1.0) > 5e-3))
    assert len(off) == 1 and off[0][0] == 0 and b[tuple(off[0])] == 1.0


def test_bad_arguments():
    with pytest.raises(ValueError, match="shape"):
        envmap.resample(np.ones((10, 20)), "latlong", "angular")
    with pytest.raises(ValueError, match="orthonormal"):
        envmap.resample(np.ones((8, 16, 3)), "latlong", "angular", rotation=np.ones((3, 3)))
    with pytest.raises(ValueError, match="width = 2 x height"):
        envmap.resample(np.ones((8, 17, 3)), "latlong", "angular")
    with pytest.raises(ValueError, match="NaN"):
        envmap.resample(np.full((8, 16, 3), np.nan), "latlong", "angular")
