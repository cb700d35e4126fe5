"""The preview's Qt-free parts: the arcball's angles and axes, the pose, and when the exact image replaces
the preview."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualstage.app.models.arcball import ViewFrame, drag_rotation, sphere_point
from dualstage.app.models.preview_view import PreviewView

# The relit view of the stage looks from the laser port (+x) toward the centre: right = +y, up = +z.
FRAME = ViewFrame.looking_along((-1.0, 0.0, 0.0))


def _angle_axis(rotation):
    angle = math.acos(np.clip((np.trace(rotation) - 1) / 2, -1, 1))
    axis = np.array(
        [rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0], rotation[1, 0] - rotation[0, 1]]
    )
    return angle, axis / np.linalg.norm(axis)


def test_the_view_frame_is_right_handed_with_z_up():
    np.testing.assert_allclose(FRAME.right, (0, 1, 0), atol=1e-12)
    np.testing.assert_allclose(FRAME.up, (0, 0, 1), atol=1e-12)
    np.testing.assert_allclose(np.cross(FRAME.right, FRAME.up), FRAME.back, atol=1e-12)


@pytest.mark.parametrize(("dx", "degrees"), [(100, 30.0), (200, 90.0), (-100, 30.0)])
def test_a_horizontal_drag_from_the_centre_turns_about_the_view_up_by_the_arc(dx, degrees):
    # 400 x 400 widget: radius 200; from the centre by half the radius is asin(0.5) = 30 degrees
    rotation = drag_rotation((200, 200), (200 + dx, 200), (400, 400), FRAME)
    angle, axis = _angle_axis(rotation)
    assert math.degrees(angle) == pytest.approx(degrees)
    np.testing.assert_allclose(axis, np.sign(dx) * FRAME.up, atol=1e-12)
    # dragging right carries what faces the viewer to the right
    assert np.sign((rotation @ FRAME.back) @ FRAME.right) == np.sign(dx)


def test_outside_the_circle_the_point_is_on_its_rim_and_no_move_is_no_turn():
    p = sphere_point(400, 200, 400, 400)
    np.testing.assert_allclose(p, (1, 0, 0))
    np.testing.assert_array_equal(drag_rotation((10, 20), (10, 20), (400, 300), FRAME), np.eye(3))


def test_the_pose_and_the_refinement():
    view = PreviewView(FRAME)
    view.set_euler_deg(30, 10, -5, now=1.0)
    np.testing.assert_allclose(view.euler_deg(), (30, 10, -5), atol=1e-9)
    assert not view.exact_due(1.1) and view.exact_due(1.31)  # rested 0.3 s
    revision = view.exact_started()
    assert not view.exact_due(5.0)  # already started for this pose
    view.key_turn("right", now=1.4)  # the pose changed while the exact relight ran
    assert not view.exact_ready(revision) and not view.showing_exact
    assert view.exact_due(1.8)
    assert view.exact_ready(view.exact_started()) and view.showing_exact
    yaw = view.euler_deg()[0]
    view.key_turn("left", now=2.0, fine=True)
    assert view.euler_deg()[0] == pytest.approx(yaw - 1.0)
    with pytest.raises(ValueError, match="not one of"):
        view.set_tonemap("reinhard")
