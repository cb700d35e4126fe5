"""Ground-truth renders against closed forms, and the 8-bit camera's response."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.truth import StageTruth
from dualstage.processing import response

from .conftest import SMALL_CAMERA

A = np.array([0.3, -0.5, 0.4])


def _linear_env(d: np.ndarray) -> np.ndarray:
    """L(d) = 1 + a . d in every channel: its cosine integrals have closed forms."""
    return np.repeat((1.0 + d @ A)[:, None], 3, axis=1)


def _hit(o: np.ndarray, d: np.ndarray, radius: float) -> np.ndarray:
    b = o @ d
    return o + (-b - math.sqrt(b * b - (o @ o - radius**2))) * d


@pytest.fixture(scope="module")
def truths() -> dict[str, StageTruth]:
    return {
        s: StageTruth(stage_config({"scene": s, "camera": SMALL_CAMERA}))
        for s in ("diffuse-sphere", "mirror-sphere")
    }


def test_diffuse_ball_under_a_linear_environment_at_infinity(truths) -> None:
    # (albedo / pi) * integral over the hemisphere of (1 + a.w) cos dw = albedo (1 + 2/3 a.n).
    truth = truths["diffuse-sphere"]
    o, d = truth.rays(np.array([0.0, 3000.0, -5000.0]), np.array([0.0, 2000.0, 4000.0]))
    got = truth.render(o, d, _linear_env, at="infinity", grid=384)
    for p in range(3):
        n = _hit(o[p], d[p], 0.16) / 0.16
        expected = np.array([0.80, 0.60, 0.45]) * (1 + 2 / 3 * A @ n)
        np.testing.assert_allclose(got[p], expected, rtol=2e-3)


def test_mirror_ball_and_background_look_the_environment_up(truths) -> None:
    truth = truths["mirror-sphere"]
    o, d = truth.rays(np.array([2000.0, 30000.0]), np.array([-1000.0, 0.0]))
    got = truth.render(o, d, _linear_env, at="infinity")
    x = _hit(o[0], d[0], 0.16)
    n = x / 0.16
    r = d[0] - 2 * (d[0] @ n) * n
    np.testing.assert_allclose(got[0], 0.9 * (1 + A @ r), rtol=1e-9)
    # The second ray misses the ball (0.4 radii off-centre): the background is the environment itself.
    np.testing.assert_allclose(got[1], 1 + A @ d[1], rtol=1e-9)
    # On the wall, the background is the environment at the wall point the ray reaches.
    wall = truth.render(o[1:], d[1:], _linear_env, at="wall")
    b = o[1] @ d[1]
    q = o[1] + (-b + math.sqrt(b * b - (o[1] @ o[1] - 1))) * d[1]
    np.testing.assert_allclose(wall[0], 1 + A @ q, rtol=1e-9)


def test_white_environment_on_the_wall_gives_the_albedo(truths) -> None:
    truth = truths["diffuse-sphere"]
    o, d = truth.rays(np.array([1000.0]), np.array([500.0]))
    got = truth.render(o, d, lambda dirs: np.ones((dirs.shape[0], 3)), at="wall")
    np.testing.assert_allclose(got[0], [0.80, 0.60, 0.45], rtol=2e-3)
    with pytest.raises(ValueError, match="at: expected"):
        truth.render(o, d, _linear_env, at="moon")  # type: ignore[arg-type]


def test_eight_bit_camera_has_the_configured_response(make_stage) -> None:
    instrument, config = make_stage(
        # Noiseless, so that what is checked is the response curve, against the bound rounding alone sets.
        {
            "scene": "diffuse-sphere",
            "camera": {**SMALL_CAMERA, "bit_depth": 8, "noise": False, "black_level_dn": 0},
        }
    )
    instrument.laser.set_enabled(True)
    instrument.galvo.move(1000, 2000)
    instrument.galvo.wait_settled()
    times = [0.25e-3 * 2**k for k in range(9)]
    frames = []
    for t in times:
        instrument.camera.set_exposure(t)
        frame = instrument.camera.grab()
        assert frame.image.dtype == np.uint8
        frames.append(frame.image)
    inverse = response.calibrate_response(np.stack(frames), times)
    codes = np.arange(40, 221)
    # Code z = 255 (x / x_clip)^(1/gamma): the inverse response is z^gamma, normalised at 128.
    expected = (codes / 128.0) ** config.camera.response_gamma
    # Rounding to codes limits how well f^-1 is known: half a code, hb(z) = |d ln f^-1 / dz| / 2 = gamma / 2z,
    # and the bound of docs/radiometry.md is 2 (hb(z) + hb(128)) in ln f^-1.
    gamma = config.camera.response_gamma
    bound = 2 * (gamma / (2 * codes) + gamma / 256)
    error = np.abs(np.log(inverse[codes]) - np.log(expected)[:, None])
    assert np.all(error < bound[:, None])
