"""Built-in maps: names, parameters, and their physical promises (irradiance, energy, orientation)."""

import math

import numpy as np
import pytest

from dualstage.processing import envmap
from dualstage.processing.envmap.builtin import direction
from dualstage.processing.errors import InputError


def irradiance(image, normal):
    """Irradiance on a surface facing ``normal``: sum of L cos(theta) dOmega over the facing half."""
    shape = image.shape[:2]
    cos = envmap.direction_map("latlong", shape) @ normal
    omega = envmap.solid_angle_map("latlong", shape)
    return (image * (np.clip(cos, 0, None) * omega)[..., None]).sum(axis=(0, 1))


def test_names():
    assert set(envmap.builtin_names()) >= {"sun-sky", "studio", "directional", "white", "orientation"}


@pytest.mark.parametrize("name", envmap.builtin_names())
def test_every_builtin_is_a_valid_latlong_map(name):
    image, layout = envmap.load_envmap(f"builtin:{name}", size=32)
    assert layout == "latlong" and image.shape == (32, 64, 3)
    assert np.all(np.isfinite(image)) and image.min() >= 0


def test_white_is_uniform_radiance_one():
    image = envmap.builtin_envmap("white", size=16)
    np.testing.assert_array_equal(image, 1.0)


@pytest.mark.parametrize("angle", [0.1, 2.0, 10.0])
def test_directional_gives_unit_irradiance_facing_it(angle):
    n = direction(30.0, 45.0)
    image = envmap.builtin_envmap("directional", size=128, angle=angle, elevation=30, azimuth=45)
    # The disc's energy is exact; within it cos(theta) >= cos(angle/2), which for 10 deg is 1 - 1e-3.
    np.testing.assert_allclose(irradiance(image, n), 1.0, rtol=2e-3)


def test_disc_coverage_is_exact_even_far_below_a_pixel():
    shape = (64, 128)
    omega = envmap.solid_angle_map("latlong", shape)
    for radius_deg in (0.001, 0.3, 5.0):
        r = math.radians(radius_deg)
        cov = envmap.disc_coverage(shape, direction(10.0, 20.0), r)
        assert (cov * omega).sum() == pytest.approx(2 * math.pi * (1 - math.cos(r)), rel=1e-12)


def test_sun_sky_magnitudes_are_those_of_a_clear_day():
    image = envmap.builtin_envmap("sun-sky", size=256, elevation=40, azimuth=-30)
    sun = direction(40.0, -30.0)
    # Sun alone: normal irradiance 30 (red channel: sun colour 1.0), plus the sky's share.
    sky_only = envmap.builtin_envmap("sun-sky", size=256, elevation=40, azimuth=-30, angle=0)
    np.testing.assert_allclose((irradiance(image, sun) - irradiance(sky_only, sun))[0], 30.0, rtol=1e-3)
    up = np.array([0.0, 0.0, 1.0])
    diffuse = irradiance(sky_only, up)
    assert 3.0 < diffuse[2] < 12.0  # direct / diffuse on a horizontal plane of ~3 to ~10 on a clear day
    assert image.max() / np.median(image) > 1e4  # the sun is far brighter than the sky


def test_studio_has_bright_softboxes_in_a_dark_room():
    image = envmap.builtin_envmap("studio", size=64)
    assert np.median(image) == pytest.approx(0.02)
    assert image.max() == pytest.approx(8.0)
    row, col = envmap.direction_to_pixel("latlong", image.shape, direction(30.0, 45.0))
    assert image[int(row), int(col), 0] == pytest.approx(8.0)


def test_orientation_octants_and_axis_marks():
    image = envmap.builtin_envmap("orientation", size=256)
    shape = image.shape

    def at(d):
        r, c = envmap.direction_to_pixel("latlong", shape, np.asarray(d, float))
        return image[int(r), int(c)]

    # Octant colour: high red where x > 0, green where y > 0, blue where z > 0 (off grid lines, labels).
    for signs in [(1, 1, 1), (1, -1, 1), (-1, 1, -1), (-1, -1, -1)]:
        d = np.array(signs) * np.array([math.cos(math.radians(50)), math.sin(math.radians(50)), 0.0])
        d[2] = 0.35 * signs[2]
        rgb = at(d / np.linalg.norm(d))
        np.testing.assert_allclose(rgb > 0.5, np.array(signs) > 0)
    # Labels are white text: there is white in the neighbourhood of each equatorial axis.
    for az in (0.0, 90.0, 180.0, -90.0):
        r, c = envmap.direction_to_pixel("latlong", shape, direction(0.0, az))
        patch = image[int(r) - 20 : int(r) + 10, max(0, int(c) - 12) : int(c) + 12]
        assert np.any(np.all(patch > 0.95, axis=-1))


def test_parameters_are_parsed_and_checked():
    name, params = envmap.parse_builtin("builtin:directional?angle=2&elevation=30&azimuth=45")
    assert name == "directional" and params == {"angle": 2.0, "elevation": 30.0, "azimuth": 45.0}
    with pytest.raises(InputError, match=r"unknown built-in environment map 'moon'.*sun-sky"):
        envmap.load_envmap("builtin:moon")
    with pytest.raises(InputError, match="has no parameter 'size'"):
        envmap.load_envmap("builtin:directional?size=3")
    with pytest.raises(InputError, match="must be a number"):
        envmap.load_envmap("builtin:directional?angle=wide")
    with pytest.raises(InputError, match="angle must be in"):
        envmap.load_envmap("builtin:directional?angle=0", size=8)
    for spec in ("builtin:directional?elevation=100", "builtin:sun-sky?elevation=-90.5"):
        with pytest.raises(InputError, match=r"elevation must be -90 to 90 degrees above the horizon"):
            envmap.parse_builtin(spec)
    assert envmap.parse_builtin("builtin:sun-sky?elevation=-90&azimuth=400")[1]["azimuth"] == 400.0


def test_load_envmap_reads_files_and_infers_the_layout(tmp_path):
    envmap.write_envmap(tmp_path / "ll.exr", np.ones((8, 16, 3), np.float32))
    assert envmap.load_envmap(tmp_path / "ll.exr").layout == "latlong"
    envmap.write_envmap(tmp_path / "sq.exr", np.ones((8, 8, 3), np.float32))
    with pytest.raises(InputError, match=r"sq\.exr: .*angular map or a mirror ball"):
        envmap.load_envmap(tmp_path / "sq.exr")
    assert envmap.load_envmap(tmp_path / "sq.exr", layout="mirrorball").layout == "mirrorball"
    envmap.write_envmap(tmp_path / "v.exr", np.ones((16, 12, 3), np.float32))
    assert envmap.load_envmap(tmp_path / "v.exr", layout="cube").layout == "cube-vertical"
    with pytest.raises(InputError, match=r"ll\.exr: the angular layout needs a square"):
        envmap.load_envmap(tmp_path / "ll.exr", layout="angular")


@pytest.mark.parametrize(
    ("elevation", "azimuth", "width", "height", "size"),
    [
        (30.0, 45.0, 40.0, 30.0, 64),
        (75.0, -90.0, 60.0, 20.0, 96),
        (5.0, 179.0, 30.0, 60.0, 80),
        (90.0, 0, 20, 20, 48),
    ],
)
def test_a_softbox_supersamples_only_near_it_and_gets_every_pixel_the_full_sum_gets(
    elevation: float, azimuth: float, width: float, height: float, size: int
) -> None:
    """The softbox's coverage, computed near the box only, is bit for bit the 4 x 4 supersampled fraction
    of every pixel of the map (a box by the pole, one across the seam, one overhead)."""
    from dualstage.processing.envmap import layouts  # noqa: PLC0415
    from dualstage.processing.envmap.builtin import _softbox, _subpixel_directions  # noqa: PLC0415

    shape = layouts.layout_shape(layouts.LATLONG, size)
    centre = direction(elevation, azimuth)
    right = np.cross(centre, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-9:
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, centre)
    rows, cols = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    d = _subpixel_directions(shape, rows.reshape(-1), cols.reshape(-1), 4)
    depth = d @ centre
    with np.errstate(divide="ignore", invalid="ignore"):
        inside = (
            (depth > 0)
            & (np.abs((d @ right) / depth) <= math.tan(math.radians(width) / 2))
            & (np.abs((d @ up) / depth) <= math.tan(math.radians(height) / 2))
        )
    full = inside.mean(axis=1).reshape(shape)
    got = _softbox(shape, centre, width, height)
    assert full.any()
    np.testing.assert_array_equal(got, full)
