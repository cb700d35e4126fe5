"""Relighting a processed virtual-stage dataset, and the stage's ground truth along the same rays."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import zarr

from dualstage.instrument.calibration import calibration_from_dict
from dualstage.instrument.dataset import Dataset
from dualstage.instrument.environment import EnvironmentMap
from dualstage.instrument.field_kernel import FieldKernel, FieldRecipe
from dualstage.instrument.process_dataset import process_dataset
from dualstage.instrument.relight_dataset import relight_dataset
from dualstage.instrument.truth_dataset import truth_dataset, truth_renderer
from dualstage.plugins.virtual_stage.truth_service import truth
from dualstage.processing import envmap
from dualstage.processing.errors import InputError
from dualstage.processing.rotation import euler_to_matrix

from ..virtual_datasets import record

ROTATION = euler_to_matrix(0.7, 0.2, -0.1)


@pytest.fixture(scope="module")
def scanned(tmp_path_factory):
    """A noiseless scan (3 x 3: a diffuse ball and four wall spots), processed."""
    dataset, stage_truth = record(tmp_path_factory.mktemp("relight") / "scan", camera={"noise": False})
    process_dataset(dataset.path)
    return dataset, stage_truth


@pytest.fixture(scope="module")
def studio():
    return EnvironmentMap.load("builtin:studio", rotation=ROTATION, size=128)


def test_relit_pixels_are_the_field_dotted_with_the_rotated_environment(scanned, studio) -> None:
    dataset, _ = scanned
    image = relight_dataset(dataset.path, studio, exposure_ev=1.5)
    group = zarr.open_group(dataset.path, mode="r")
    field = group["field/reflectance"][...].astype(np.float64)
    texels, omega = group["field/texels"][...], group["field/solid_angle"][...]
    fish = calibration_from_dict(dataset.calibration).fisheye_calibration()
    light = envmap.envmap_to_fisheye(studio.image, studio.layout, fish, rotation=ROTATION)
    lighting = light[texels[:, 0], texels[:, 1]] * omega[:, None]
    expected = np.einsum("rcnk,nk->rck", field, lighting) * 2**1.5
    assert image.shape == (3, 3, 3)
    np.testing.assert_allclose(image, expected, rtol=1e-10)


def _smooth_environment() -> EnvironmentMap:
    """A sky of ``1 + a . d`` and a broad warm lobe: no edges, so texel size does not matter."""
    shape = envmap.layout_shape("latlong", 128)
    d = envmap.direction_map("latlong", shape)
    lobe = np.array([0.5, 0.5, 0.7]) / np.linalg.norm([0.5, 0.5, 0.7])
    image = (1 + 0.5 * d @ np.array([0.3, -0.5, 0.4]))[..., None] + 3 * np.exp(-(1 - d @ lobe) / 0.1)[
        ..., None
    ] * np.array([1.0, 0.8, 0.5])
    return EnvironmentMap(image, "latlong", rotation=ROTATION)


def test_relit_image_matches_the_ground_truth(scanned) -> None:
    dataset, stage_truth = scanned
    env = _smooth_environment()
    relit = relight_dataset(dataset.path, env)
    rendered = truth_dataset(dataset.path, env)
    kernel = FieldKernel(FieldRecipe.from_dataset(dataset.calibration, dataset.plan))
    fish = kernel.calibration.fisheye_calibration()
    lighting = env.fisheye_radiance(fish)[kernel.valid] * kernel.solid_angle[kernel.valid][:, None]
    commands = np.asarray(dataset.telemetry("command")[0])
    for i in range(3):
        for j in range(3):
            exact = stage_truth.reflectance_function(*map(float, commands[i, j]))[kernel.valid] * lighting
            # The field holds no light from ports and from the wall the ball hides (5 % of a downward
            # pixel's light here); over the rest the relit pixel is the exact sum of the noiseless chain,
            # whose field is within 0.13 % of the truth (test_process_dataset). Measured within 0.13 %.
            np.testing.assert_allclose(relit[i, j], exact[kernel.measured].sum(axis=0), rtol=5e-3)
            # The render traces the scene with its own quadrature, and it sees the environment through the
            # camera and stand ports, which are holes in every recorded reflectance function: up to 0.7 %
            # of the light of the ball's top and bottom. Wall spots agree to 0.08 %.
            np.testing.assert_allclose(rendered[i, j], exact.sum(axis=0), rtol=0.01)


def test_truth_under_a_rotation_is_the_truth_of_the_rotated_map(scanned) -> None:
    dataset, _ = scanned
    plain = EnvironmentMap.load("builtin:studio", size=64)
    rotated_map = envmap.rotate_envmap(plain.image, plain.layout, ROTATION)
    a = truth_dataset(dataset.path, EnvironmentMap(plain.image, plain.layout, rotation=ROTATION))
    b = truth_dataset(dataset.path, EnvironmentMap(rotated_map, plain.layout))
    np.testing.assert_allclose(a, b, rtol=0.03)  # two resamplings of one 64-row map: filtering differs


def test_point_lookups_are_bilinear_on_the_rotated_map() -> None:
    # L = 1 + a . d is reproduced by a bilinear look-up to its curvature over one pixel.
    a = np.array([0.3, -0.5, 0.4])
    shape = envmap.layout_shape("latlong", 64)
    image = 1.0 + envmap.direction_map("latlong", shape) @ a
    env = EnvironmentMap(np.repeat(image[..., None], 3, axis=2), "latlong", rotation=ROTATION)
    d = np.random.default_rng(2).normal(size=(200, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # L'(d) = L(R^-1 d)
    expected = 1.0 + (d @ ROTATION) @ a
    np.testing.assert_allclose(env.radiance(d)[:, 0], expected, atol=0.01)
    with pytest.raises(InputError, match=r"directions: expected shape \(M, 3\)"):
        env.radiance(np.zeros(3))


def test_an_unprocessed_dataset_has_nothing_to_relight(tmp_path) -> None:
    dataset, _ = record(tmp_path / "scan", rows=1, cols=1, block=(1, 1), dark_frames=0)
    with pytest.raises(InputError, match="has no reflectance field yet; run `dualstage process"):
        relight_dataset(dataset.path, "builtin:white")
    # An unfinished scan cannot be processed: the advice is to finish it first (not to run process, which
    # would send the operator on to --resume).
    unfinished, _ = record(tmp_path / "unfinished", rows=2, cols=3, skip=((1, 0, 1),))
    advice = f"the scan is unfinished: finish it with `dualstage scan --resume {unfinished.path}`, then run"
    with pytest.raises(InputError, match=re.escape(advice)):
        relight_dataset(unfinished.path, "builtin:white")


def test_only_simulated_datasets_have_a_ground_truth(scanned, tmp_path) -> None:
    dataset, _ = scanned
    real = Dataset.create(
        tmp_path / "real",
        dataset.layout,
        plan=dataset.plan,
        calibration=dataset.calibration,
        instrument={"plugins": {"galvo": {"name": "serial-galvo"}}},
        rays=dataset.rays(),
    )
    with pytest.raises(InputError, match="not a simulated dataset"):
        truth_renderer(real)
    with pytest.raises(ValueError, match="not recorded by the virtual stage"):
        truth({"kind": "something else"})
    with pytest.raises(ValueError, match=r"virtual_stage configuration: camera\.width"):
        truth(
            {"kind": "virtual stage", "virtual_stage": {**dataset.instrument["virtual_stage"], "camera": {}}}
        )
    with pytest.raises(InputError, match="exposure: must be a finite number of EV"):
        relight_dataset(dataset.path, "builtin:white", exposure_ev=math.inf)
