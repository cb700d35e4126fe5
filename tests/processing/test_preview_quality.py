"""The preview's error figures on images whose answers are known, truncated PCA, and the comparison."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dualstage.processing.errors import InputError
from dualstage.processing.preview_compare import compare_previews
from dualstage.processing.preview_pca import pca_transport, relight_pca
from dualstage.processing.preview_quality import bright_ratios, flicker, p95_relative, quality, relative_l2


def _image(seed: int = 3, shape: tuple[int, ...] = (20, 10, 3)) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.5, 1.5, size=shape)


def test_relative_l2_and_p95() -> None:
    exact = _image()
    assert relative_l2(1.1 * exact, exact) == pytest.approx(0.1)
    assert relative_l2(exact, exact) == 0.0
    # 10 of 200 pixels (5 %) 50 % off, 9 (4.5 %) 30 % off, the rest exact: the 95th percentile falls
    # between the 30 % and 50 % pixels (numpy interpolates linearly): 0.3 + 0.05 * 0.2.
    approx = exact.copy().reshape(-1, 3)
    approx[:10] *= 1.5
    approx[10:19] *= 1.3
    assert p95_relative(approx.reshape(exact.shape), exact) == pytest.approx(0.31)
    # A black pixel counts its error against 1 % of the mean pixel.
    dark = exact.copy()
    dark[0, 0] = 0
    off = dark.copy()
    off[0, 0] = 0.001
    mean = np.linalg.norm(dark, axis=-1).mean()
    ratios = np.zeros(200)
    ratios[0] = math.sqrt(3) * 0.001 / (0.01 * mean)
    assert p95_relative(off, dark) == pytest.approx(float(np.percentile(ratios, 95)))
    assert relative_l2(np.ones((2, 3)), np.zeros((2, 3))) == math.inf


def test_bright_ratios_look_at_the_exact_images_brightest_pixels() -> None:
    exact = np.ones((1000, 3))
    exact[:5] = 100.0  # 0.5 % of 1000: the highlight
    dimmed = exact.copy()
    dimmed[:5] *= 0.8
    dimmed[7] = 50.0  # a spurious bright pixel elsewhere is not part of the highlight
    peak, energy = bright_ratios(dimmed, exact)
    assert peak == pytest.approx(0.8) and energy == pytest.approx(0.8)
    blurred = exact.copy()
    blurred[:5] = [[100.0] * 3, [90.0] * 3, [80.0] * 3, [70.0] * 3, [60.0] * 3]
    assert bright_ratios(blurred, exact) == pytest.approx((1.0, 0.8))
    with pytest.raises(InputError, match="no highlight"):
        bright_ratios(exact, np.zeros_like(exact))


def test_flicker_counts_only_error_that_changes_between_frames() -> None:
    frames = np.stack([_image(seed) for seed in range(6)])
    steady = frames + 0.1  # the same error in every frame: nothing flickers
    assert flicker(steady, frames) == pytest.approx(0.0, abs=1e-12)
    jumping = frames.copy()
    jumping[::2] += 0.1  # +0.1 in every other frame: each step changes the error by 0.1 everywhere
    expected = math.sqrt(0.01 * frames[0].size / (frames**2).sum(axis=(1, 2, 3)).mean())
    assert flicker(jumping, frames) == pytest.approx(expected)
    with pytest.raises(InputError, match="F >= 2"):
        flicker(frames[:1], frames[:1])


def test_quality_collects_the_figures() -> None:
    exact = _image()
    figures = quality(exact * 0.9, exact)
    assert figures["relative_l2"] == pytest.approx(0.1)
    assert figures["peak_ratio"] == pytest.approx(0.9) and figures["energy_ratio"] == pytest.approx(0.9)
    with pytest.raises(InputError, match="two equal shapes"):
        quality(exact[:2], exact)


def _lobes(rows: int, cols: int, n: int) -> np.ndarray:
    x = np.linspace(0, 1, n)
    field = np.zeros((rows, cols, n, 3))
    for i in range(rows):
        for j in range(cols):
            field[i, j] = np.exp(-((x - (i * cols + j) / (rows * cols)) ** 2) / 0.01)[:, None]
    return field * np.array([1.0, 0.5, 0.25])


def test_pca_of_a_rank_one_field_is_exact_and_a_truncated_one_is_the_best_fit() -> None:
    n = 64
    shape = np.sin(np.linspace(0, 3, n))
    field = np.einsum("rc,n,k->rcnk", _image(4, (2, 3)), shape, np.array([1.0, 0.5, 2.0]))
    light = _image(5, (n, 3))
    pca = pca_transport(field, 1)
    assert pca.rank == 1 and pca.coefficients.dtype == np.float32
    np.testing.assert_allclose(relight_pca(pca, light), np.einsum("rcnk,nk->rck", field, light), rtol=1e-5)
    lobes = _lobes(3, 4, n)
    full = pca_transport(lobes, 36)  # 3P = 36 rows: full rank
    np.testing.assert_allclose(
        relight_pca(full, light), np.einsum("rcnk,nk->rck", lobes, light), rtol=1e-5, atol=1e-6
    )
    with pytest.raises(InputError, match="rank: expected 1 to 36"):
        pca_transport(lobes, 37)


def test_the_comparison_lists_every_scheme_under_every_lighting() -> None:
    size = 8
    texels = np.argwhere(np.ones((size, size), bool)).astype(np.int32)
    field = _lobes(3, 3, size * size)
    sweep = np.stack([_image(seed, (size * size, 3)) for seed in range(3)])
    lightings = {"flat": np.ones((1, size * size, 3)), "sweep": sweep}
    # The 4 x 4 block does not fit a budget of 8: skipped.
    haar = [
        ("global", 0, "float32"),
        ("count", 0, "float32"),
        ("relative", 0, "float16"),
        ("global", 2, "float32"),
        ("global", 4, "float32"),
    ]
    rows = compare_previews(
        field, texels, size, lightings, budget=8, haar=haar, ranks=[4], lighting_terms=[64]
    )
    schemes = [
        "haar global",
        "haar count",
        "haar relative float16",
        "haar global + coarse 2x2",
        "pca rank 4",
        "haar lighting top 64",
    ]
    assert [r["scheme"] for r in rows] == [s for s in schemes for _ in range(2)] and len(rows) == 12
    assert all(r["lighting"] == name for r, name in zip(rows, ["flat", "sweep"] * 6, strict=True))
    # All 64 lighting terms of the 8 x 8 domain against every transport term: the exact relight.
    assert all(r["relative_l2"] < 1e-6 for r in rows[-2:])
    assert rows[0]["flicker"] is None and rows[1]["flicker"] >= 0 and rows[1]["exact_motion"] > 0
    assert rows[0]["terms_per_pixel"] == 8 and rows[-3]["terms_per_pixel"] == 4
