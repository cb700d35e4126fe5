"""The fused chain (processing/hdr_fast.py, instrument/field_fast.py) against the numpy reference.

The merge is the reference's arithmetic in its order, so its radiance and clip flags are compared bit for
bit; the field differs only by the float64 summation order of L_avg, so it is compared to float32
rounding (relative L2 below 1e-6: the float16 the field is stored in rounds at 5e-4).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import zarr

from dualstage.instrument.dataset import Dataset
from dualstage.instrument.field_kernel import FieldKernel, FieldRecipe
from dualstage.instrument.process_dataset import process_dataset
from dualstage.processing import hdr
from dualstage.processing.hdr_fast import merge_linear_elements

from ..virtual_datasets import record

NOISE = {"black_level": 64.0, "saturation": 4095.0, "gain": 1.7, "read_noise": 2.3}


@pytest.mark.parametrize("dtype", ["uint16", "uint8"])
@pytest.mark.parametrize("with_dark", [False, True])
def test_the_fused_merge_is_the_reference_bit_for_bit(dtype, with_dark):
    rng = np.random.default_rng(4)
    saturation = 4095.0 if dtype == "uint16" else 255.0
    noise = {**NOISE, "saturation": saturation, "black_level": 16.0 if dtype == "uint8" else 64.0}
    times = np.array([2e-6, 6e-5, 2e-3, 3e-2])
    shape = (4, 20, 30, 3)
    # every regime: dark (below black too), mid-range, near and at the clip, clipped in every exposure
    light = rng.choice([0.0, 50.0, 5e3, 1e5, 2e6, 1e10], size=shape[1:]) * rng.uniform(0.5, 1.5, shape[1:])
    mean = noise["black_level"] + light[None] * times[:, None, None, None]
    raw = np.clip(rng.normal(mean, 3.0 + np.sqrt(mean) / 3), 0, saturation).astype(dtype)
    dark = rng.normal(noise["black_level"], 1.5, shape).astype(np.float32) if with_dark else None
    frames = (
        raw
        if dark is None
        else hdr.subtract_dark(raw, dark, **{k: noise[k] for k in ("black_level", "saturation")})
    )
    reference = hdr.merge_linear(frames, times, **noise)
    index = np.arange(raw[0].size, dtype=np.int64)
    offsets = None if dark is None else dark.reshape(4, -1)
    radiance, clipped = merge_linear_elements(raw.reshape(4, -1), index, times, offsets, **noise)
    assert reference.clipped.any() and not reference.clipped.all()
    np.testing.assert_array_equal(radiance, reference.radiance.ravel())
    np.testing.assert_array_equal(clipped, reference.clipped.ravel())
    some = index[::7]  # a subset merges the same
    part, _ = merge_linear_elements(raw.reshape(4, -1), some, times, offsets, **noise)
    np.testing.assert_array_equal(part, reference.radiance.ravel()[some])


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    """3 x 3 scan pixels of the glossy ball: the wall spots, highlights and a clipped bracket."""
    dataset, _ = record(tmp_path_factory.mktemp("fused") / "scan", scene="glossy-sphere")
    return dataset


def test_the_fused_pixel_is_the_reference_pixel_to_float32_rounding(scan):
    recipe = FieldRecipe.from_dataset(scan.calibration, scan.plan)
    fused, reference = FieldKernel(recipe), FieldKernel(dataclasses.replace(recipe, fused=False))
    assert fused.fused is not None and reference.fused is None
    dark = np.asarray(scan.dark[:], dtype=np.float32).mean(axis=1)
    times = np.asarray(scan.layout.exposure_times)
    for i, j in [(0, 0), (1, 1), (2, 1)]:
        frames = np.asarray(scan.frames[:, i, j])
        r, c, l_avg = fused.pixel(frames, times, dark)
        r0, c0, l0 = reference.pixel(frames, times, dark)
        assert np.linalg.norm(r - r0) <= 1e-6 * np.linalg.norm(r0)
        np.testing.assert_array_equal(c, c0)
        np.testing.assert_allclose(l_avg, l0, rtol=1e-12)


def test_process_writes_the_reference_field(scan, tmp_path):
    process_dataset(scan.path)
    fused = np.asarray(zarr.open_group(scan.path, mode="r")["field/reflectance"][...], dtype=np.float64)
    process_dataset(scan.path, reference=True)
    reference = np.asarray(zarr.open_group(scan.path, mode="r")["field/reflectance"][...], dtype=np.float64)
    assert np.linalg.norm(fused - reference) <= 1e-6 * np.linalg.norm(reference)
    assert Dataset.open(scan.path).is_complete()
