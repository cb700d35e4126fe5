"""Rotation conventions: yaw about +z, pitch about +y, roll about +x; quaternions scalar first."""

import math

import numpy as np
import pytest

from dualstage.processing import rotation
from dualstage.processing.errors import InputError


def test_yaw_quarter_turn_moves_plus_x_to_plus_y():
    r = rotation.euler_to_matrix(math.pi / 2)
    np.testing.assert_allclose(rotation.rotate_directions(r, [1.0, 0.0, 0.0]), [0, 1, 0], atol=1e-15)


def test_pitch_and_roll_axes():
    # Right-handed quarter turns: about +y, +z goes to +x; about +x, +y goes to +z.
    np.testing.assert_allclose(rotation.euler_to_matrix(0, math.pi / 2, 0) @ [0, 0, 1], [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(rotation.euler_to_matrix(0, 0, math.pi / 2) @ [0, 1, 0], [0, 0, 1], atol=1e-15)


def test_euler_round_trip_and_orthonormality():
    rng = np.random.default_rng(3)
    for yaw, pitch, roll in rng.uniform([-math.pi, -1.5, -math.pi], [math.pi, 1.5, math.pi], (200, 3)):
        m = rotation.euler_to_matrix(yaw, pitch, roll)
        np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(m) == pytest.approx(1.0)
        np.testing.assert_allclose(rotation.matrix_to_euler(m), [yaw, pitch, roll], atol=1e-9)


def test_quaternion_matches_axis_angle_and_round_trips():
    angle = 0.7
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    q = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])
    m = rotation.quaternion_to_matrix(q)
    # Rodrigues' formula is the independent truth.
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    np.testing.assert_allclose(m, np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k, atol=1e-14)
    np.testing.assert_allclose(rotation.matrix_to_quaternion(m), q, atol=1e-12)
    rng = np.random.default_rng(4)
    for raw in rng.normal(size=(100, 4)):
        unit = raw / np.linalg.norm(raw) * np.sign(raw[0])
        back = rotation.matrix_to_quaternion(rotation.quaternion_to_matrix(unit))
        np.testing.assert_allclose(back, unit, atol=1e-12)


def test_bad_rotations_are_refused():
    with pytest.raises(InputError, match="zero"):
        rotation.quaternion_to_matrix([0, 0, 0, 0])
    with pytest.raises(InputError, match="four finite"):
        rotation.quaternion_to_matrix([1, 0, 0])
    with pytest.raises(InputError, match="yaw"):
        rotation.euler_to_matrix(float("nan"))
    with pytest.raises(InputError, match="orthonormal"):
        rotation.matrix_to_euler(np.diag([1.0, 1.0, -1.0]))
