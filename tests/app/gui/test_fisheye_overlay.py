"""The monitor's direction grid, port markers, masks and read-out against the fisheye model's truths."""

import math

import numpy as np
import pytest

from dualstage.app.models.fisheye_overlay import (
    OBJECT_TINT,
    PORT_TINT,
    direction_angles,
    direction_grid,
    overlay_rgba,
    pixel_direction_readout,
    port_markers,
)
from dualstage.instrument.calibration import calibration_from_dict
from dualstage.instrument.plugin import PluginKind
from dualstage.instrument.registry import PluginRegistry
from dualstage.processing.fisheye import (
    FisheyeCalibration,
    direction_to_pixel,
    object_mask,
    pixel_to_direction,
    pixel_to_normalized,
    port_mask,
)


def _calibration_dict():
    registry = PluginRegistry()
    options = {"virtual-stage": {"scene": "glossy-sphere"}}
    instrument = registry.build_instrument("virtual-stage", options=options)
    return registry.spec("virtual-stage", PluginKind.INSTRUMENT).extras["calibration"](instrument)


@pytest.fixture(scope="module")
def calibration():
    """The virtual stage's calibration: off-centre circle, roll and a radial correction."""
    return calibration_from_dict(_calibration_dict())


IDEAL = FisheyeCalibration.centred(384, margin=4.0)


def _angle_difference(a, b):
    return (np.asarray(a) - b + 180.0) % 360.0 - 180.0


@pytest.mark.parametrize("which", ["ideal", "virtual-stage"])
def test_grid_points_have_the_stated_azimuth_and_elevation(which, calibration):
    calib = IDEAL if which == "ideal" else calibration.fisheye_calibration()
    lines = direction_grid(calib, azimuth_step_deg=30, elevation_step_deg=30, samples=91)
    azimuths = sorted(line.value_deg for line in lines if line.kind == "azimuth")
    elevations = sorted(line.value_deg for line in lines if line.kind != "azimuth")
    assert azimuths == [30.0 * k for k in range(12)]
    assert elevations == [-60.0, -30.0, 0.0, 30.0, 60.0]
    assert [line.value_deg for line in lines if line.kind == "horizon"] == [0.0]
    for line in lines:
        keep = np.isfinite(line.rows)
        assert keep.sum() == 91  # the circle lies inside the sensor: nothing is broken off
        azimuth, elevation = direction_angles(pixel_to_direction(calib, line.rows, line.cols))
        if line.kind == "azimuth":
            # the nadir and the zenith ends have no azimuth
            assert np.isclose(elevation[0], -90.0, atol=1e-6) and np.isclose(elevation[-1], 90.0, atol=1e-6)
            inner = np.abs(elevation) < 89.0
            assert np.max(np.abs(_angle_difference(azimuth[inner], line.value_deg))) < 1e-6
        else:
            assert np.max(np.abs(elevation - line.value_deg)) < 1e-6
            # a full circle, closed: 0, 4, ..., 356, 0 degrees
            assert np.max(np.abs(_angle_difference(azimuth, np.linspace(0.0, 360.0, 91)))) < 1e-6


def test_horizon_of_an_ideal_lens_lies_at_the_equator_radius():
    (horizon,) = [line for line in direction_grid(IDEAL) if line.kind == "horizon"]
    u, v = pixel_to_normalized(IDEAL, horizon.rows, horizon.cols)
    np.testing.assert_allclose(np.hypot(u, v), math.sqrt(2.0) * math.sin(math.radians(22.5)), atol=1e-12)


def test_azimuth_zero_points_right_and_ninety_up_at_zero_roll():
    lines = {line.value_deg: line for line in direction_grid(IDEAL) if line.kind == "azimuth"}
    right, up = lines[0.0], lines[90.0]
    # image right = +x (toward the laser port), image up = +y: a physical view looking down
    assert np.all(right.cols[1:] > IDEAL.cx) and np.allclose(right.rows, IDEAL.cy)
    assert np.all(up.rows[1:] < IDEAL.cy) and np.allclose(up.cols, IDEAL.cx)


def test_lines_are_broken_where_they_leave_the_sensor():
    cropped = FisheyeCalibration(width=300, height=300, cx=150.0, cy=150.0, radius=200.0)
    lines = direction_grid(cropped, samples=361)
    for line in lines:
        finite = np.isfinite(line.rows)
        assert np.array_equal(finite, np.isfinite(line.cols))
        assert np.all((line.rows[finite] >= 0) & (line.rows[finite] <= 300))
        assert np.all((line.cols[finite] >= 0) & (line.cols[finite] <= 300))
    (sixty,) = [line for line in lines if line.kind == "elevation" and line.value_deg == 60.0]
    # r(elevation 60) = sqrt(2) sin(37.5 deg) R = 172 px: only the diagonals of this circle leave the sensor
    assert 0 < np.isnan(sixty.rows).sum() < 361


def test_readout_of_the_centre_is_the_nadir_and_outside_is_none(calibration):
    calib = calibration.fisheye_calibration()
    azimuth_elevation = pixel_direction_readout(calib, calib.cy, calib.cx)
    assert azimuth_elevation is not None
    assert azimuth_elevation[1] == pytest.approx(-90.0, abs=1e-9)
    assert pixel_direction_readout(calib, 0.5, 0.5) is None  # a sensor corner, outside the circle
    assert pixel_direction_readout(calib, calib.cy, calib.cx + calib.radius + 1.0) is None


def test_readout_names_the_direction_a_pixel_sees(calibration):
    calib = calibration.fisheye_calibration()
    for azimuth, elevation in [(0.0, 15.0), (135.0, -40.0), (300.0, 70.0)]:
        a, e = math.radians(azimuth), math.radians(elevation)
        direction = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
        row, col = direction_to_pixel(calib, direction)
        readout = pixel_direction_readout(calib, float(row), float(col))
        assert readout is not None
        assert abs(_angle_difference(readout[0], azimuth)) < 1e-6
        assert readout[1] == pytest.approx(elevation, abs=1e-6)


def test_port_markers_sit_on_their_ports(calibration):
    calib = calibration.fisheye_calibration()
    markers = {m.name: m for m in port_markers(calibration)}
    assert set(markers) == {"camera", "laser", "stand"}
    laser = next(p for p in calibration.ports() if p.name == "laser")
    seen = pixel_to_direction(calib, markers["laser"].row, markers["laser"].col)
    np.testing.assert_allclose(seen, laser.direction, atol=1e-9)
    assert (markers["stand"].row, markers["stand"].col) == pytest.approx((calib.cy, calib.cx), abs=1e-9)
    # the zenith is the whole rim; its marker is the rim's top point
    camera = markers["camera"]
    assert (camera.row, camera.col) == pytest.approx((calib.cy - calib.radius, calib.cx))


def test_a_camera_port_is_marked_even_when_the_calibration_declares_none():
    data = _calibration_dict()
    data["sphere"]["ports"] = [p for p in data["sphere"]["ports"] if p["name"] != "camera"]
    names = [m.name for m in port_markers(calibration_from_dict(data))]
    assert sorted(names) == ["camera", "laser", "stand"]


def test_overlay_tints_exactly_the_object_and_the_ports(calibration):
    calib = calibration.fisheye_calibration()
    ports = calibration.ports()
    rgba = overlay_rgba(calib, ports, calibration.sphere.object_radius)
    assert rgba.shape == (calib.height, calib.width, 4) and rgba.dtype == np.uint8
    hidden = object_mask(calib, calibration.sphere.object_radius)
    holes = port_mask(calib, ports) & ~hidden
    assert hidden.sum() > 100 and holes.sum() > 100  # both tints are exercised
    assert np.all(rgba[hidden] == OBJECT_TINT)
    assert np.all(rgba[holes] == PORT_TINT)
    assert np.all(rgba[~(hidden | holes)] == 0)
    assert 0 < OBJECT_TINT[3] < 255 and 0 < PORT_TINT[3] < 255  # semi-transparent
