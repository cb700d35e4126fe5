"""The preview cache on scans of the virtual stage's glossy and mirror balls: what ``process`` stores,
``load_preview``, the compression's error against the exact relight, and the errors for a missing or
stale cache.

The scans are 10 x 10 pixels over the ball and the wall around it (a 128 px camera: a 128 x 128 Haar
domain, 12 000 texels), noiseless so that the figures are the compression's alone.
"""

from __future__ import annotations

import numpy as np
import pytest
import zarr

from dualstage.instrument.dataset import Dataset
from dualstage.instrument.dataset_info import dataset_info
from dualstage.instrument.environment import EnvironmentMap
from dualstage.instrument.preview_cache import (
    PREVIEW_VERSION,
    default_budget,
    load_preview,
    preview_attributes,
    write_preview,
)
from dualstage.instrument.process_dataset import process_dataset
from dualstage.instrument.relight_dataset import field_fisheye, relight_dataset
from dualstage.processing.errors import InputError
from dualstage.processing.preview_compress import LEVEL_WEIGHT, compress_transport
from dualstage.processing.preview_quality import quality
from dualstage.processing.preview_support import support_bits, texel_cells
from dualstage.processing.preview_transport import relight_transport
from dualstage.processing.rotation import euler_to_matrix

from ..virtual_datasets import record

CAMERA = {"noise": False, "width": 128, "height": 128, "cx": 64.4, "cy": 63.6, "radius": 62.0}
ROTATION = euler_to_matrix(0.7, 0.2, -0.1)
ENVIRONMENTS = ("builtin:studio", "builtin:sun-sky", "builtin:directional?angle=2")


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    """Processed glossy and mirror scans (``process`` writes their preview caches)."""
    root = tmp_path_factory.mktemp("preview")
    out = {}
    for scene in ("glossy-sphere", "mirror-sphere"):
        dataset, _ = record(root / scene, scene=scene, rows=10, cols=10, block=(4, 4), camera=CAMERA)
        process_dataset(dataset.path)
        out[scene] = dataset
    return out


@pytest.fixture(scope="module")
def lightings(scans):
    """Radiance times solid angle per texel of each environment (the same fisheye for both scans)."""
    dataset = scans["glossy-sphere"]
    calib = field_fisheye(dataset)
    group = zarr.open_group(dataset.path, mode="r")
    texels, omega = group["field/texels"][...], group["field/solid_angle"][...]
    out = {}
    for spec in ENVIRONMENTS:
        env = EnvironmentMap.load(spec, rotation=ROTATION, size=128)
        out[spec] = env.fisheye_radiance(calib)[texels[:, 0], texels[:, 1]] * omega[:, None]
    return out


def _field(dataset: Dataset):
    group = zarr.open_group(dataset.path, mode="r")
    return group["field/reflectance"], group["field/texels"][...]


def _exact(dataset: Dataset, lighting: np.ndarray) -> np.ndarray:
    field, _ = _field(dataset)
    return np.einsum("rcnk,nk->rck", np.asarray(field[...], dtype=np.float64), lighting)


def test_process_stores_a_preview_that_load_preview_returns(scans) -> None:
    dataset = scans["glossy-sphere"]
    assert dataset_info(dataset)["preview"] is True
    cache = load_preview(dataset.path)
    transport, texels, solid_angle, fisheye = cache
    group = zarr.open_group(dataset.path, mode="r")
    np.testing.assert_array_equal(texels, group["field/texels"][...])
    np.testing.assert_array_equal(solid_angle, group["field/solid_angle"][...])
    assert fisheye == field_fisheye(dataset)
    # 100 pixels share the frame's 12 M terms up to the 2048 a pixel the budget stops at.
    assert default_budget(100) == 2048 and default_budget(200 * 200) == 300 and default_budget(10**6) == 64
    assert (transport.rows, transport.cols, transport.size, transport.terms) == (10, 10, 128, 204800)
    assert transport.values.dtype == np.float32
    # What process stored is what compressing the field again gives.
    field, _ = _field(dataset)
    again = compress_transport(field, texels, 128, budget=2048)
    for name in ("offsets", "index", "values", "support"):
        np.testing.assert_array_equal(getattr(transport, name), getattr(again, name))
    assert transport.nonnegative is again.nonnegative is bool(np.all(field[...] >= 0))
    # each pixel's support bits: a bit a cell of 1 x 1 texels at S = 128, set where its function is not 0
    assert transport.support is not None and transport.support.shape == (100, 128 * 128 // 32)
    np.testing.assert_array_equal(
        transport.support, support_bits(field[...].reshape(100, -1, 3), texel_cells(texels, 128, 100), 512)
    )
    attrs = preview_attributes(dataset.path)
    assert attrs["version"] == PREVIEW_VERSION and attrs["scheme"]["selection"] == "global"
    assert attrs["scheme"]["level_weight"] == LEVEL_WEIGHT
    assert attrs["bytes"] == transport.nbytes and attrs["seconds"]["total"] > 0
    # The self-check: at 2048 terms a pixel a small scan's preview is all but exact (docs/preview.md:
    # within 1 % under the sun and sky); white light, all low frequencies, within 1e-4 (measured 8e-6
    # and 0.06 %).
    check = attrs["self_check"]
    assert check["white"]["relative_l2"] < 1e-4 and check["builtin:sun-sky"]["relative_l2"] < 0.01


def test_without_a_budget_the_preview_is_the_exact_relight(scans, lightings) -> None:
    dataset = scans["mirror-sphere"]
    field, texels = _field(dataset)
    env = EnvironmentMap.load("builtin:sun-sky", rotation=ROTATION, size=128)
    exact = relight_dataset(dataset.path, env)
    lighting = lightings["builtin:sun-sky"]
    full = relight_transport(compress_transport(field, texels, 128, budget=None), lighting, texels)
    # float32 values: each coefficient within ~2 log2(S) roundings of 2^-24 of its block's absolute sum
    # (tests/processing/test_preview_compress.py), which for a wall spot of 300/sr next to the sun is
    # 1e-5 of the pixel at most (measured 2e-5 worst): 1e-4.
    np.testing.assert_allclose(full, exact, rtol=1e-4, atol=1e-4 * float(np.abs(exact).mean()))
    # float16 values would round each coefficient by 2^-11 of itself: a wall spot's large coefficients
    # leak a ghost of its peak onto the sun beside it (measured 10 % of that pixel): why values are float32.
    half = compress_transport(field, texels, 128, budget=None, dtype="float16")
    ghost = np.abs(relight_transport(half, lighting, texels) - exact).sum(axis=-1) / exact.sum(axis=-1)
    assert ghost.max() > 0.01


@pytest.mark.parametrize("spec", ENVIRONMENTS)
def test_at_160_terms_a_pixel_the_error_is_within_the_measured_figures(scans, lightings, spec) -> None:
    # 160 terms a pixel: what a 200 x 200 scan got until FRAME_TERMS became 12 M (300 a pixel). On this
    # coarse 10 x 10 scan neighbouring pixels see different things (a wall spot moves 6 texels from one
    # pixel to the next), so the default keeps one row a pixel: transformed across pixels, the mirror's
    # spots spread over many more coefficients than the budget (measured 5.6 %, 93 % and 1360 % under the
    # three lights, against 0.003 %, 0.12 % and 2.9 % per pixel), and the glossy ball is 2-3 x worse
    # (docs/preview.md).
    # docs/preview.md measured the per-pixel scheme on 32 x 32 (128 px) and 16 x 16 (256 px) scans, worst
    # of four rotations: the glossy ball within 2 % (studio), 9 % (sun and sky) and 13 % (2-degree light)
    # relative L2, its highlight's peak within 6 %. This scan of the same ball must be no worse (measured
    # 1.1 %, 6.8 %, 4.0 % and 4.1 %).
    limits = {"builtin:studio": 0.02, "builtin:sun-sky": 0.09, "builtin:directional?angle=2": 0.13}
    lighting = lightings[spec]
    figures = {}
    for name in ("glossy", "mirror"):
        field, texels = _field(scans[f"{name}-sphere"])
        exact = _exact(scans[f"{name}-sphere"], lighting)
        for across in (None, True):
            transport = compress_transport(field, texels, 128, budget=160, across_pixels=across)
            assert transport.pixel_size == (16 if across else 0)
            figures[name, across] = quality(relight_transport(transport, lighting, texels), exact)
        assert figures[name, None]["relative_l2"] < figures[name, True]["relative_l2"] / 1.5
    glossy, mirror = figures["glossy", None], figures["mirror", None]
    assert glossy["relative_l2"] < limits[spec]
    assert abs(glossy["peak_ratio"] - 1) < 0.06
    # A mirror's reflectance function is one spot, a dozen Haar terms; a glossy lobe needs hundreds. Under
    # the area lights the mirror is measured 57 and 350 times closer here (25 times on the 32 x 32 scan);
    # under the 2-degree light no pixel here sees the light, and what is left of the dim image is the
    # truncation's ghosts (measured 2.9 %).
    if spec != "builtin:directional?angle=2":
        assert mirror["relative_l2"] < glossy["relative_l2"] / 10
    assert abs(mirror["peak_ratio"] - 1) < 0.01


def test_the_global_rule_spends_terms_on_the_glossy_ball_not_the_wall(scans) -> None:
    dataset = scans["glossy-sphere"]
    field, texels = _field(dataset)
    counts = np.diff(compress_transport(field, texels, 128, budget=160, across_pixels=False).offsets)
    counts = counts.reshape(10, 10)
    origins, directions = (np.asarray(a, dtype=np.float64) for a in dataset.rays())
    # A ray misses the ball (radius 0.16 at the centre) when its closest approach is farther than that.
    along = -(origins * directions).sum(axis=-1, keepdims=True)
    ball = np.linalg.norm(origins + along * directions, axis=-1) < 0.16
    assert 10 < ball.sum() < 90
    # A wall spot needs a few dozen terms, a glossy lobe hundreds (measured 48 and 300 on average).
    assert counts[ball].mean() > 3 * counts[~ball].mean()
    assert counts.max() == 640  # the cap, 4 x 160


def test_a_missing_stale_or_foreign_cache_is_refused_with_what_to_do(tmp_path) -> None:
    dataset, _ = record(tmp_path / "scan", rows=2, cols=2, block=(2, 2), dark_frames=0)
    path = dataset.path
    with pytest.raises(InputError, match="has no reflectance field yet; run `dualstage process"):
        write_preview(dataset)
    process_dataset(path)
    assert load_preview(path).transport.rows == 2

    # `process` writes field/ anew, with the time in its attributes (here only the time changes, as when
    # the field is processed again by a dualstage without the preview writer): the cache is stale.
    zarr.open_group(path, mode="r+")["field"].attrs["created"] = "1999-01-01T00:00:00Z"
    with pytest.raises(InputError, match=rf"{path}: the preview cache is stale: the field was processed"):
        load_preview(path)
    write_preview(Dataset.open(path))
    assert load_preview(path).transport.rows == 2

    root = zarr.open_group(path, mode="r+")
    root["preview"].attrs["version"] = PREVIEW_VERSION + 1
    with pytest.raises(InputError, match=f"version {PREVIEW_VERSION + 1}, this dualstage reads version"):
        load_preview(path)
    del root["preview"]
    root.create_group("preview")  # as an interrupted write leaves it: arrays, then attributes
    with pytest.raises(InputError, match="preview cache is incomplete"):
        load_preview(path)
    del root["preview"]
    with pytest.raises(InputError, match=rf"{path}: has no preview cache; run `dualstage process {path}`"):
        load_preview(path)
    assert dataset_info(Dataset.open(path))["preview"] is False
