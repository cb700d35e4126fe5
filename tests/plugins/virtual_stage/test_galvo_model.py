"""The two-mirror galvo model: directions, signs, the mirror separation, and the laser port."""

from __future__ import annotations

import math

import numpy as np

from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.galvo_model import enters_port, laser_port_direction, scanner_from_config
from dualstage.processing.laser_frame import TwoMirrorScanner


def _geometry(**galvo: object) -> TwoMirrorScanner:
    config = stage_config({"galvo": galvo} if galvo else {})
    return scanner_from_config(config.galvo, config.sphere)


def test_zero_command_aims_at_the_centre_from_outside_the_laser_port() -> None:
    config = stage_config()
    g = scanner_from_config(config.galvo, config.sphere)
    origins, directions = g.rays([0], [0])
    port = laser_port_direction(config.sphere)
    assert math.isclose(np.linalg.norm(origins[0]), 1.0 + config.galvo.standoff, rel_tol=1e-12)
    np.testing.assert_allclose(origins[0] / np.linalg.norm(origins[0]), port, atol=1e-12)
    np.testing.assert_allclose(directions[0], -port, atol=1e-12)


def test_positive_commands_move_right_and_up_as_the_virtual_camera_sees() -> None:
    # The virtual camera looks along -x from the laser port: right is +y, up is +z (DESIGN).
    g = _geometry()
    _, d = g.rays([0, 4000, 0], [0, 0, 4000])
    assert d[1, 1] > d[0, 1] + 0.01 and abs(d[1, 2] - d[0, 2]) < 0.01
    assert d[2, 2] > d[0, 2] + 0.01 and abs(d[2, 1]) < 1e-12


def test_each_mirror_turns_the_beam_by_twice_its_angle() -> None:
    g = _geometry(nonlinearity_x=0.0, nonlinearity_y=0.0)
    for x, y in ((8000, 0), (0, -8000)):
        _, d = g.rays([0, x], [0, y])
        angle = math.acos(float(d[0] @ d[1]))
        mechanical = math.radians(12.0) * (abs(x) + abs(y)) / 32768
        assert math.isclose(angle, 2 * mechanical, rel_tol=1e-9)


def test_mirror_separation_makes_the_rays_miss_a_common_point() -> None:
    # With separated mirrors, turning the x mirror moves the exit point on the y mirror.
    apart = _geometry()
    o, _ = apart.rays([-20000, 0, 20000], [0, 0, 0])
    assert np.ptp(o[:, 1]) > 1e-3
    together = _geometry(mirror_separation_m=0.0)
    o, _ = together.rays([-20000, 0, 20000], [5000, 0, -5000])
    assert np.ptp(o, axis=0).max() < 1e-12


def test_rays_outside_the_port_are_blocked() -> None:
    config = stage_config()
    g = scanner_from_config(config.galvo, config.sphere)
    port = laser_port_direction(config.sphere)
    half = math.radians(config.sphere.laser_port_half_angle_deg)
    o, d = g.rays([0, 30000, 32767], [0, 30000, 32767])
    inside = enters_port(o, d, port, half)
    assert inside[0] and inside[1]
    narrow = enters_port(o, d, port, math.radians(0.5))
    assert narrow[0] and not narrow[2]
