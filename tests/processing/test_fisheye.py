"""Fisheye geometry against the analytic truths of the equisolid model (docs/conventions.md)."""

import math

import numpy as np
import pytest

from dualstage.processing import fisheye
from dualstage.processing.errors import InputError
from dualstage.processing.fisheye import FisheyeCalibration, Port

CALIBRATIONS = [
    FisheyeCalibration.centred(384),
    FisheyeCalibration(width=400, height=380, cx=203.3, cy=187.9, radius=181.4, roll=math.radians(7.5)),
    FisheyeCalibration(
        width=384, height=384, cx=190.2, cy=194.7, radius=185.0, roll=-0.2, radial=(0.03, -0.02)
    ),
]


@pytest.mark.parametrize("calib", CALIBRATIONS)
def test_solid_angles_sum_to_four_pi(calib):
    total = fisheye.solid_angle_map(calib).sum()
    assert total == pytest.approx(4 * math.pi, rel=1e-3)


def test_solid_angle_density_is_eight_cos_phi_for_the_ideal_lens():
    calib = FisheyeCalibration.centred(100)
    u = np.linspace(0, 0.99, 50)
    rays = fisheye.normalized_to_camera_ray(calib, u, np.zeros_like(u))
    cos_phi = -rays[:, 2]
    np.testing.assert_allclose(fisheye.solid_angle_density(calib, u, 0 * u), 8 * cos_phi, rtol=1e-12)


def test_solid_angle_density_matches_a_finite_difference_jacobian_with_radial_correction():
    # Map a small square of the image to the sphere and measure its solid angle from the cross product.
    calib = CALIBRATIONS[2]
    h = 1e-5
    for u0, v0 in [(0.1, 0.2), (-0.5, 0.3), (0.6, -0.6)]:
        p = fisheye.camera_ray_to_sphere(
            fisheye.normalized_to_camera_ray(calib, [u0, u0 + h, u0], [v0, v0, v0 + h])
        )
        area = np.linalg.norm(np.cross(p[1] - p[0], p[2] - p[0]))
        assert fisheye.solid_angle_density(calib, u0, v0) == pytest.approx(area / h**2, rel=1e-4)


@pytest.mark.parametrize("calib", CALIBRATIONS)
def test_pixel_direction_pixel_round_trip(calib):
    rng = np.random.default_rng(1)
    rows = rng.uniform(0, calib.height, 20000)
    cols = rng.uniform(0, calib.width, 20000)
    u, v = fisheye.pixel_to_normalized(calib, rows, cols)
    inside = np.hypot(u, v) < 0.999  # the rim is one point (the zenith): no round trip there
    d = fisheye.pixel_to_direction(calib, rows[inside], cols[inside])
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-12)
    rows2, cols2 = fisheye.direction_to_pixel(calib, d)
    err = np.hypot(rows2 - rows[inside], cols2 - cols[inside])
    assert err.max() < 1e-3


@pytest.mark.parametrize("calib", CALIBRATIONS)
def test_centre_sees_the_nadir_rim_the_zenith_and_the_equator_ring(calib):
    centre = fisheye.pixel_to_direction(calib, calib.cy, calib.cx)
    np.testing.assert_allclose(centre, [0, 0, -1], atol=1e-12)
    angles = np.linspace(0, 2 * np.pi, 37)
    rows, cols = fisheye.normalized_to_pixel(calib, np.cos(angles), np.sin(angles))
    zenith = np.tile([0, 0, 1.0], (37, 1))
    np.testing.assert_allclose(fisheye.pixel_to_direction(calib, rows, cols), zenith, atol=1e-7)
    if not calib.radial:
        r = math.sqrt(2) * math.sin(math.radians(22.5))
        rows, cols = fisheye.normalized_to_pixel(calib, r * np.cos(angles), r * np.sin(angles))
        d = fisheye.pixel_to_direction(calib, rows, cols)
        np.testing.assert_allclose(d[:, 2], 0, atol=1e-12)


def test_image_orientation_is_an_unmirrored_view_looking_down():
    # Zero roll: image right is +x, image up is +y. A point right of centre sees a wall point at +x.
    calib = FisheyeCalibration.centred(200)
    right = fisheye.pixel_to_direction(calib, 100, 150)
    up = fisheye.pixel_to_direction(calib, 50, 100)
    assert right[0] > 0.5 and abs(right[1]) < 1e-12
    assert up[1] > 0.5 and abs(up[0]) < 1e-12


def test_roll_turns_the_image_azimuth():
    calib = FisheyeCalibration.centred(200, roll=math.radians(90))
    d = fisheye.pixel_to_direction(calib, 100, 150)  # image right now sees +y
    assert d[1] > 0.5 and abs(d[0]) < 1e-12


def test_masks():
    calib = FisheyeCalibration.centred(256)
    valid = fisheye.valid_mask(calib)
    omega = fisheye.solid_angle_map(calib)
    assert valid.sum() == pytest.approx(math.pi * 128**2, rel=0.01)
    laser = Port("laser", (math.cos(math.radians(15)), 0.0, math.sin(math.radians(15))), math.radians(5))
    ports = fisheye.port_mask(calib, [laser])
    # The cap's solid angle 2 pi (1 - cos a) is what the masked pixels cover.
    cap = 2 * math.pi * (1 - math.cos(math.radians(5)))
    assert omega[ports].sum() == pytest.approx(cap, rel=0.05)
    obj = fisheye.object_mask(calib, 0.25)
    # The object hides camera rays with sin(phi) < 0.25: a disc of normalised radius sqrt(2) sin(phi/2).
    r_obj = math.sqrt(2) * math.sin(math.asin(0.25) / 2)
    assert obj.sum() == pytest.approx(math.pi * (r_obj * 128) ** 2, rel=0.03)
    assert not (obj & ~valid).any()


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"radius": -3.0}, "radius"),
        ({"radius": float("nan")}, "radius"),
        ({"cx": float("inf")}, "cx"),
        ({"width": 0}, "width"),
        ({"radial": (-2.0,)}, "radial"),
    ],
)
def test_inconsistent_calibration_is_refused_with_the_field_named(kwargs, field):
    base = {"width": 100, "height": 100, "cx": 50.0, "cy": 50.0, "radius": 48.0}
    with pytest.raises(InputError, match=field):
        FisheyeCalibration(**{**base, **kwargs})


def test_from_dict_names_unknown_and_missing_fields():
    calib = CALIBRATIONS[2]
    assert FisheyeCalibration.from_dict(calib.to_dict()) == calib
    with pytest.raises(InputError, match=r"cam.toml: unknown field.*radious"):
        FisheyeCalibration.from_dict({**calib.to_dict(), "radious": 3}, source="cam.toml")
    with pytest.raises(InputError, match=r"missing field.*cx"):
        FisheyeCalibration.from_dict({"width": 3, "height": 3, "cy": 1, "radius": 1})


def test_camera_port_takes_in_the_partial_rim_pixels():
    calib = FisheyeCalibration.centred(128)
    omega = fisheye.solid_angle_map(calib)
    camera = Port("camera", (0.0, 0.0, 1.0), math.radians(10))
    mask = fisheye.port_mask(calib, [camera])
    # The cap near the zenith is the thin outer ring of the image: its pixels' solid angles add up to it.
    assert omega[mask].sum() == pytest.approx(2 * math.pi * (1 - math.cos(math.radians(10))), rel=0.02)
    rim = (omega > 0) & ~fisheye.valid_mask(calib)
    assert rim.any()
    assert mask[rim].all()
    assert not mask[omega == 0].any()


@pytest.mark.parametrize("roll_deg", [0.0, 1.3, -4.7, 33.0])
def test_port_coverage_is_the_share_of_each_pixel_in_the_port(roll_deg):
    calib = FisheyeCalibration(
        width=384, height=384, cx=193.6, cy=190.8, radius=187.5, roll=math.radians(roll_deg), radial=(0.015,)
    )
    port = Port("laser", (math.cos(math.radians(15)), 0.0, math.sin(math.radians(15))), math.radians(3))
    cover = fisheye.port_coverage(calib, [port])
    omega = fisheye.solid_angle_map(calib)
    cap = 2 * math.pi * (1 - math.cos(port.half_angle))
    # 64 samples a pixel: the cap's area to a few parts in a thousand (the centre mask alone: 5 %)
    assert (cover * omega).sum() == pytest.approx(cap, rel=0.005)
    # The covered area is symmetric about the radial line through the port's centre: its centroid's
    # azimuth is the port's, which is what the roll is read from. Measured over six rolls: at most 0.0043
    # degrees; a centre-sampled mask is off by up to 0.04 (0.08 px at the port's image radius).
    rows, cols = fisheye.pixel_centres(calib)
    r = (cover * rows).sum() / cover.sum()
    c = (cover * cols).sum() / cover.sum()
    u, v = fisheye.pixel_to_normalized(calib, np.array(r), np.array(c))
    seen_deg = math.degrees(math.atan2(float(v), float(u)) + calib.roll)
    assert abs(math.remainder(seen_deg, 360.0)) < 0.01
    # every pixel with any share in the port is off the wall mask, every other in-circle pixel on it
    wall = fisheye.wall_mask(calib, [port])
    assert not (wall & (cover > 0)).any()
    assert np.array_equal(wall | (cover > 0), fisheye.valid_mask(calib) | (cover > 0))
    assert ((cover > 0) & (cover < 1)).sum() > 20  # edge pixels exist and are fractional


@pytest.mark.parametrize("radial", [(0.03,), (0.03, -0.02), (0.05, 0.01, -0.03, 0.02)])
def test_the_lens_curve_derivative_and_inverse(radial):
    # g(s) = s + s (1 - s^2) p(s^2): its derivative against a central difference (step 1e-6, so the
    # difference is good to about 1e-10), and Newton's inverse to rounding.
    s = np.linspace(0.0, 1.0, 2001)
    h = 1e-6
    difference = (fisheye._radial_forward(s + h, radial) - fisheye._radial_forward(s - h, radial)) / (2 * h)
    np.testing.assert_allclose(fisheye._radial_derivative(s, radial), difference, rtol=0, atol=1e-9)
    r = fisheye._radial_forward(s, radial)
    np.testing.assert_allclose(fisheye._radial_inverse(r, radial), s, rtol=0, atol=1e-14)


def test_the_solid_angle_map_is_a_fresh_array_each_call():
    # Kept between calls for speed: a caller that scales its copy must not change the next caller's.
    calib = CALIBRATIONS[2]
    first = fisheye.solid_angle_map(calib)
    first *= 0.0
    again = fisheye.solid_angle_map(calib)
    assert again.sum() == pytest.approx(4 * math.pi, rel=1e-3)
    listed = FisheyeCalibration(**{**vars(calib), "radial": [0.03, -0.02]})  # unhashable: not kept
    np.testing.assert_array_equal(fisheye.solid_angle_map(listed), again)
