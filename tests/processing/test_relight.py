"""Relighting: exact look-ups for delta reflectance functions, linearity, streaming over on-disk fields."""

import tracemalloc

import dask.array as da
import numpy as np
import pytest
import zarr

from dualstage.processing import fisheye
from dualstage.processing.errors import InputError
from dualstage.processing.relight import lighting_vector, relight, relight_with_lighting

CALIB = fisheye.FisheyeCalibration.centred(48)
VALID = fisheye.valid_mask(CALIB)
OMEGA = fisheye.solid_angle_map(CALIB)[VALID]  # (N,) the valid texels, row-major
N = OMEGA.size


def _random_field(rng, pixels, texels=N, channels=3):
    return rng.uniform(0.0, 1.0, (pixels, texels, channels))


def _environment(rng, count=None, texels=N):
    shape = (texels, 3) if count is None else (count, texels, 3)
    return rng.lognormal(0.0, 1.5, shape)  # HDR-like: a few bright texels


def _reference(field, omega, env):
    return np.einsum("pnc,...nc->...pc", field, env * omega[:, None])


def test_delta_reflectance_functions_look_up_the_environment_exactly():
    rng = np.random.default_rng(0)
    texel_of_pixel = rng.integers(0, N, 200)
    field = np.zeros((200, N, 3))
    # A spot of unit integral: what a ray that misses the object and lights the wall directly records.
    field[np.arange(200), texel_of_pixel, :] = 1.0 / OMEGA[texel_of_pixel, None]
    env = _environment(rng)
    relit = relight(field, OMEGA, env)
    error = np.abs(relit / env[texel_of_pixel] - 1.0).max()
    assert error < 1e-14


def test_relighting_is_linear_in_the_field_and_in_the_light():
    rng = np.random.default_rng(1)
    f, g = _random_field(rng, 30), _random_field(rng, 30)
    l1, l2 = _environment(rng), _environment(rng)
    a, b = 0.7, 2.5
    np.testing.assert_allclose(
        relight(a * f + b * g, OMEGA, l1), a * relight(f, OMEGA, l1) + b * relight(g, OMEGA, l1), rtol=1e-12
    )
    np.testing.assert_allclose(
        relight(f, OMEGA, a * l1 + b * l2), a * relight(f, OMEGA, l1) + b * relight(f, OMEGA, l2), rtol=1e-12
    )
    np.testing.assert_allclose(relight(f, OMEGA, l1), _reference(f, OMEGA, l1), rtol=1e-12)


def test_many_environments_in_one_pass_equal_separate_calls():
    rng = np.random.default_rng(2)
    field = _random_field(rng, 40)
    envs = _environment(rng, count=5)
    together = relight(field, OMEGA, envs)
    assert together.shape == (5, 40, 3)
    for e in range(5):
        np.testing.assert_allclose(together[e], relight(field, OMEGA, envs[e]), rtol=1e-12)


def test_lighting_vector_selects_texels_row_major_and_weights_by_solid_angle():
    rng = np.random.default_rng(3)
    image = rng.uniform(0, 5, (2, CALIB.height, CALIB.width, 3))
    full_omega = fisheye.solid_angle_map(CALIB)
    lighting = lighting_vector(image, full_omega, texels=VALID)
    assert lighting.shape == (2, N, 3)
    np.testing.assert_allclose(lighting, image[:, VALID] * OMEGA[:, None])
    field = _random_field(rng, 7)
    np.testing.assert_allclose(
        relight_with_lighting(field, lighting), relight(field, OMEGA, image[:, VALID]), rtol=1e-12
    )


def test_memmap_field_streams_in_bounded_memory(tmp_path):
    rng = np.random.default_rng(4)
    pixels = 3000
    path = tmp_path / "field.f32"
    field = np.memmap(path, dtype=np.float32, mode="w+", shape=(pixels, N, 3))
    for s in range(0, pixels, 500):
        field[s : s + 500] = rng.uniform(0, 1, (min(500, pixels - s), N, 3))
    field.flush()
    env = _environment(rng, count=2)
    in_memory = relight(np.array(field), OMEGA, env)

    reader = np.memmap(path, dtype=np.float32, mode="r", shape=(pixels, N, 3))
    chunk = 20 * N * 3 * 8  # 20 virtual pixels per block, float64 working copy
    calls = []
    tracemalloc.start()
    streamed = relight(reader, OMEGA, env, max_chunk_bytes=chunk, progress=lambda d, t: calls.append((d, t)))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    np.testing.assert_allclose(streamed, in_memory, rtol=1e-12)
    # Budget: the float64 block, the lighting (C, N, E) and the output (E, P, C) plus small change;
    # the float32 field itself is 3000 * N * 12 bytes, ~40x the chunk, and the mapping is not Python memory.
    fixed = env.nbytes * 2 + streamed.nbytes * 2
    assert peak < 3 * chunk + fixed, f"peak {peak} B vs chunk {chunk} B"
    assert field.nbytes > 10 * (3 * chunk + fixed)
    assert calls[-1] == (pixels, pixels)
    assert len(calls) == pixels // 20


def test_zarr_and_dask_fields_give_the_same_result(tmp_path):
    rng = np.random.default_rng(5)
    data = _random_field(rng, 100).astype(np.float32)
    env = _environment(rng)
    store = zarr.create_array(
        store=str(tmp_path / "field.zarr"), shape=data.shape, chunks=(16, N, 3), dtype="f4"
    )
    store[:] = data
    reopened = zarr.open_array(str(tmp_path / "field.zarr"), mode="r")
    expected = relight(data, OMEGA, env)
    np.testing.assert_allclose(
        relight(reopened, OMEGA, env, max_chunk_bytes=40 * N * 3 * 8), expected, rtol=1e-12
    )
    lazy = da.from_array(data, chunks=(25, N, 3))
    np.testing.assert_allclose(
        relight(lazy, OMEGA, env, max_chunk_bytes=10 * N * 3 * 8), expected, rtol=1e-12
    )


def test_field_is_not_modified():
    rng = np.random.default_rng(6)
    field = _random_field(rng, 5)
    env = _environment(rng)
    before, env_before = field.copy(), env.copy()
    relight(field, OMEGA, env, max_chunk_bytes=1)
    np.testing.assert_array_equal(field, before)
    np.testing.assert_array_equal(env, env_before)


@pytest.mark.parametrize(
    ("field", "omega", "env", "name"),
    [
        (np.zeros((2, N)), OMEGA, np.ones((N, 3)), "field"),
        (np.zeros((2, N + 1, 3)), OMEGA, np.ones((N, 3)), "field"),
        (np.zeros((2, N, 3)), OMEGA, np.ones((N, 4)), "field"),
        (np.zeros((2, N, 3)), OMEGA[:-1], np.ones((N, 3)), "environment"),
        (np.zeros((2, N, 3)), OMEGA[:, None], np.ones((N, 3)), "solid_angle"),
        (np.zeros((2, N, 3)), -OMEGA, np.ones((N, 3)), "solid_angle"),
        (np.zeros((2, N, 3)), OMEGA, np.ones(N), "environment"),
        (np.zeros((2, N, 3)), OMEGA, np.full((N, 3), np.nan), "environment"),
        (np.zeros((2, N, 3)), OMEGA, np.full((N, 3), np.inf), "environment"),
        (np.zeros((2, N, 3)), OMEGA, -np.ones((N, 3)), "environment"),
        (np.full((2, N, 3), np.nan), OMEGA, np.ones((N, 3)), "field"),
        (np.zeros((2, N, 3), dtype=complex), OMEGA, np.ones((N, 3)), "field"),
    ],
)
def test_bad_input_names_the_argument(field, omega, env, name):
    with pytest.raises(InputError, match=name):
        relight(field, omega, env)


def test_bad_options_and_lighting_are_refused():
    with pytest.raises(InputError, match="max_chunk_bytes"):
        relight(np.zeros((1, N, 3)), OMEGA, np.ones((N, 3)), max_chunk_bytes=0)
    with pytest.raises(InputError, match="texels"):
        lighting_vector(np.ones((4, 4, 3)), np.ones((4, 4)), texels=np.ones((4, 4)))
    with pytest.raises(InputError, match="lighting"):
        relight_with_lighting(np.zeros((1, N, 3)), np.full((N, 3), np.nan))
