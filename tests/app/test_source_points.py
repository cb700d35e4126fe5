"""The compact sources the preview's lighting pass integrates finely: which map pixels they are
(``source_points``, numpy) and which fisheye texels the GPU marks for them (``source_mark.vert``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualstage.app.preview import source_points as sp
from dualstage.instrument.environment import EnvironmentMap
from dualstage.processing.envmap import layouts
from dualstage.processing.fisheye import direction_to_pixel
from dualstage.processing.rotation import euler_to_matrix

from .test_gl_preview import SUN, glossy, mirror, smooth_environment  # noqa: F401  (fixtures)


def test_a_disc_is_taken_whole_and_smooth_light_not_at_all() -> None:
    disc = EnvironmentMap.load("builtin:directional?angle=2", size=512).image
    mask = sp.source_pixels(disc)
    lit = disc.max(axis=-1) > 0
    # the whole disc (its inside as well as its rim, 76 pixels with the ring round it), nothing far off
    assert mask[lit].all() and 40 <= lit.sum() < mask.sum() <= 2 * lit.sum() + 60
    rows, cols = np.nonzero(mask)
    lit_rows, lit_cols = np.nonzero(lit)
    assert rows.min() >= lit_rows.min() - 1 and rows.max() <= lit_rows.max() + 1
    assert cols.min() >= lit_cols.min() - 1 and cols.max() <= lit_cols.max() + 1
    image, _ = smooth_environment()
    assert not sp.source_pixels(image).any()
    # a softbox's pixels each carry a small share of a studio's energy: its edges are the cells' to refine
    assert not sp.source_pixels(EnvironmentMap.load("builtin:studio", size=256).image).any()


def test_many_stars_keep_the_brightest_pixels() -> None:
    rng = np.random.default_rng(3)
    image = np.full((256, 512, 3), 1e-3)
    rows, cols = rng.choice(np.arange(8, 248, 4), 600), rng.choice(np.arange(0, 512, 4), 600)
    image[rows, cols] = 50.0 / np.sin((rows[:, None] + 0.5) * math.pi / 256)  # the same energy each
    mask = sp.source_pixels(image)
    # 600 stars of a share above 1e-3 each, with their rings over 4096 pixels: the stars themselves stay
    assert mask.sum() == sp.MAX_PIXELS and mask[rows, cols].all()


def test_footprint_points_cover_a_pixels_bilinear_reach() -> None:
    h = 64
    image = np.zeros((h, 2 * h, 3))
    image[20, 37] = 1e3
    spacing = math.radians(1.0)
    points = sp.source_points(image, spacing)
    rows, cols = layouts.direction_to_pixel("latlong", image.shape, points.astype(np.float64))
    # the pixel and the ring round it (source_pixels), each over the two pixels round its centre that the
    # bilinear look-ups spread it over: rows 18.5 to 22.5, columns 35.5 to 39.5; on a grid finer than
    # ``spacing``
    assert rows.min() == pytest.approx(18.5, abs=1e-4) and rows.max() == pytest.approx(22.5, abs=1e-4)
    assert cols.min() == pytest.approx(35.5, abs=1e-4) and cols.max() == pytest.approx(39.5, abs=1e-4)
    side = math.isqrt(points.shape[0] // 9)
    assert 9 * side * side == points.shape[0] and 2 * math.pi / h / (side - 1) <= spacing
    assert np.allclose(np.linalg.norm(points, axis=1), 1, atol=1e-6)
    assert sp.source_points(np.ones((h, 2 * h, 3)), spacing).shape == (0, 3)


def test_the_gpu_marks_the_texels_a_sun_lands_on(ctx, mirror) -> None:  # noqa: F811  (pytest fixtures)
    env = EnvironmentMap.load(SUN, size=256)
    renderer = mirror.renderer(ctx)
    renderer.set_environment(env)
    calib = mirror.calib
    assert calib.roll != 0  # the roll is undone in the shader: a wrong sign would move every mark
    sun = np.argwhere(sp.source_pixels(env.image))
    centres = layouts.pixel_to_direction("latlong", env.image.shape, sun[:, 0] + 0.5, sun[:, 1] + 0.5)
    for rotation in (euler_to_matrix(0.7, 0.2, -0.1), euler_to_matrix(2.0, -0.5, 0.3), np.eye(3)):
        renderer.lighting_pass(rotation)
        marks = renderer.read_source_marks()
        rows, cols = direction_to_pixel(calib, centres @ rotation.T)
        inside = np.hypot(*((rows, cols) - np.array([[calib.cy], [calib.cx]]))) < calib.radius - 2
        assert inside.any()
        r, c = np.floor(rows[inside]).astype(int), np.floor(cols[inside]).astype(int)
        assert marks[r, c].all()  # every sun pixel's texel (the CPU's projection of its centre)
        # and nothing more than the footprint's texels and the ring round them
        marked = np.argwhere(marks)
        near = np.abs(marked[:, None, :] - np.stack([r, c], axis=1)[None]).max(axis=2).min(axis=1)
        assert near.max() <= 3 and marks.sum() <= 25 * len(r) + 50
    renderer.release()


def test_smooth_light_marks_nothing(ctx, glossy) -> None:  # noqa: F811
    image, layout = smooth_environment()
    renderer = glossy.renderer(ctx)
    renderer.set_environment(EnvironmentMap(image, layout))
    renderer.lighting_pass(euler_to_matrix(0.3, 0.1, 0.0))
    assert not renderer.read_source_marks().any()
    renderer.release()
