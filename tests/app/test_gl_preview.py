"""The GPU preview renderer in a standalone EGL context (no Qt): each pass against its CPU reference, and the
whole frame against the exact relight.

The transports here keep every non-zero Haar coefficient of the field (an untruncated transport), so the only
difference left between the preview and the exact relight is how the two sample the environment over a
fisheye texel.
"""

from __future__ import annotations

import dataclasses
import math

import moderngl
import numpy as np
import pytest
import zarr

from dualstage.app.preview.buffer_texture import GlFunctions
from dualstage.app.preview.gl_context import GlUnavailableError, standalone_context
from dualstage.app.preview.gl_preview import GlPreviewRenderer
from dualstage.app.preview.gpu_data import CHUNK_TERMS
from dualstage.instrument.dataset import Dataset
from dualstage.instrument.environment import EnvironmentMap
from dualstage.instrument.process_dataset import process_dataset
from dualstage.instrument.relight_dataset import field_fisheye, relight_dataset
from dualstage.processing import envmap, tonemap
from dualstage.processing.envmap.domains import fisheye_domain
from dualstage.processing.envmap.resample import resample_to_domain
from dualstage.processing.errors import InputError
from dualstage.processing.haar import haar2, haar_size
from dualstage.processing.preview_compress import compress_transport
from dualstage.processing.preview_quality import quality
from dualstage.processing.preview_support import GATE_CELLS, lit_cells, texel_cells
from dualstage.processing.preview_transport import PreviewTransport, lighting_image, relight_transport
from dualstage.processing.rotation import euler_to_matrix

from ..virtual_datasets import record

ROTATIONS = (
    euler_to_matrix(0.7, 0.2, -0.1),
    euler_to_matrix(2.0, -0.5, 0.3),
    euler_to_matrix(-1.2, 0.9, 0.4),
)
SUN = "builtin:directional?angle=2&elevation=30&azimuth=20"  # a disc of 2 degrees diameter
U32 = 2.0**-24  # float32's unit roundoff


@pytest.fixture(autouse=True)
def no_gl_errors(request):
    """Every test that draws leaves no OpenGL error behind (moderngl's own tests check the same)."""
    yield
    if "ctx" in request.fixturenames:
        assert request.getfixturevalue("ctx").error == "GL_NO_ERROR"


class Scan:
    """A processed virtual-stage scan: its field, texels, fisheye and an untruncated transport."""

    def __init__(self, path) -> None:
        self.path = path
        group = zarr.open_group(path, mode="r")
        self.field = group["field/reflectance"][...].astype(np.float64)
        self.texels = group["field/texels"][...]
        self.omega = group["field/solid_angle"][...]
        self.calib = field_fisheye(Dataset.open(path))
        self.transport = full_transport(
            self.field, self.texels, haar_size(self.calib.height, self.calib.width)
        )

    def lighting(self, light):
        """``relight_dataset``'s lighting from a fisheye radiance image (H, W, 3)."""
        return light[self.texels[:, 0], self.texels[:, 1]] * self.omega[:, None]

    def relit(self, lighting):
        return np.einsum("rcnk,nk->rck", self.field, lighting)

    def renderer(self, ctx, transport=None) -> GlPreviewRenderer:
        return GlPreviewRenderer(ctx, transport or self.transport, self.texels, self.omega, self.calib)


def full_transport(field, texels, size, dtype=np.float32) -> PreviewTransport:
    """Every non-zero Haar coefficient of every pixel's reflectance function (until the compressor)."""
    rows, cols, n, _ = field.shape
    images = np.zeros((rows * cols, size, size, 3))
    images[:, texels[:, 0], texels[:, 1]] = field.reshape(rows * cols, n, 3)
    coefficients = haar2(images, axes=(1, 2)).reshape(rows * cols, size * size, 3)
    keep = np.any(coefficients != 0, axis=-1)
    pixel, index = np.nonzero(keep)
    offsets = np.concatenate([[0], np.cumsum(keep.sum(axis=1))]).astype(np.int64)
    return PreviewTransport(
        rows, cols, size, offsets, index.astype(np.uint32), coefficients[pixel, index].astype(dtype)
    )


@pytest.fixture(scope="module")
def glossy(tmp_path_factory) -> Scan:
    # 4 x 6: not square, so a transposed or flipped image cannot pass
    dataset, _ = record(
        tmp_path_factory.mktemp("glossy") / "scan",
        scene="glossy-sphere",
        rows=4,
        cols=6,
        block=(2, 3),
        camera={"noise": False},
    )
    process_dataset(dataset.path)
    return Scan(dataset.path)


@pytest.fixture(scope="module")
def mirror(tmp_path_factory) -> Scan:
    dataset, _ = record(
        tmp_path_factory.mktemp("mirror") / "scan",
        scene="mirror-sphere",
        rows=6,
        cols=6,
        block=(3, 3),
        camera={"noise": False},
    )
    process_dataset(dataset.path)
    return Scan(dataset.path)


def haar_magnitudes(image):
    """What bounds each Haar coefficient's rounding: the same sums as ``haar2`` over ``|image|``, with every
    sign made +, in the Mallat layout (``(S, S, 3)``)."""
    out = np.abs(image).astype(np.float64)
    s = out.shape[0]
    while s > 1:
        block = out[:s, :s]
        total = (block[0::2, 0::2] + block[0::2, 1::2] + block[1::2, 0::2] + block[1::2, 1::2]) / 2
        out[:s, :s] = np.tile(total, (2, 2, 1))
        s //= 2
    return out


def smooth_environment() -> tuple[np.ndarray, str]:
    """A sky of ``1 + a . d`` and a broad warm lobe: no edges (as test_relight_dataset's)."""
    shape = envmap.layout_shape("latlong", 128)
    d = envmap.direction_map("latlong", shape)
    lobe = np.array([0.5, 0.5, 0.7]) / np.linalg.norm([0.5, 0.5, 0.7])
    sky = 1 + 0.5 * d @ np.array([0.3, -0.5, 0.4])
    return sky[..., None] + 3 * np.exp(-(1 - d @ lobe) / 0.1)[..., None] * np.array(
        [1.0, 0.8, 0.5]
    ), "latlong"


def assert_floors(image, reference, what) -> None:
    """The issue's benchmark floors, in processing.preview_quality's terms: relative L2 <= 1 %, p95 of the
    per-pixel relative error <= 5 %, peak ratio (the brightest pixels) in [0.95, 1.05]."""
    # a lit image, not the bounce subtraction's residue around black (its most negative pixel)
    assert reference.max() > 100 * max(-reference.min(), 0.0), what
    figures = quality(image, reference)
    l2, p95, peak = figures["relative_l2"], figures["p95_relative"], figures["peak_ratio"]
    assert l2 <= 0.01 and p95 <= 0.05 and 0.95 <= peak <= 1.05, (what, l2, p95, peak)


# -- pass 1: the lighting --------------------------------------------------------------------------------


def test_lighting_pass_is_the_environment_over_each_texel(ctx, glossy) -> None:
    image, layout = smooth_environment()
    turn, own = euler_to_matrix(-0.4, 0.5, 0.2), ROTATIONS[0]
    renderer = glossy.renderer(ctx)
    # the map's own rotation first, then the frame's: the light at d ends up at turn @ own @ d
    renderer.set_environment(EnvironmentMap(image, layout, rotation=own))
    renderer.lighting_pass(turn)
    gpu = renderer.read_lighting().astype(np.float64)
    cpu = glossy.lighting(EnvironmentMap(image, layout, rotation=turn @ own).fisheye_radiance(glossy.calib))
    relative = np.abs(gpu - cpu) / cpu
    # Two quadratures of one smooth integral (the CPU: 3 x 3 jittered cells and energy balancing; the GPU:
    # 2 x 2 cell centres, each looked up at its cell's mip level). Against a 16 x 16 CPU gather each is
    # off by up to ~1 % at a few texels whose footprint crosses the map's pole (a lat-long mip texel there
    # is a long thin box on the sphere: measured 1.1 % CPU) and by a few 1e-4 elsewhere (median 3.0e-4
    # apart, max 1.8 %).
    assert np.median(relative) < 1e-3 and relative.max() < 0.02
    assert abs(gpu.sum() / cpu.sum() - 1) < 1e-4  # measured 2.4e-5
    renderer.release()


def test_other_layouts_go_up_as_lat_long(ctx, glossy) -> None:
    image, layout = smooth_environment()
    cube = EnvironmentMap(envmap.resample(image, layout, "cube", size=48), "cube", rotation=ROTATIONS[0])
    renderer = glossy.renderer(ctx)
    renderer.set_environment(cube)  # resampled to lat-long once, without its rotation
    renderer.lighting_pass(ROTATIONS[1])
    gpu = renderer.read_lighting().astype(np.float64)
    cpu = glossy.lighting(
        EnvironmentMap(cube.image, "cube", rotation=ROTATIONS[1] @ ROTATIONS[0]).fisheye_radiance(
            glossy.calib
        )
    )
    # one resampling more than the CPU's: a little more blur (median 8e-4, a few texels 3 %), energy kept
    relative = np.abs(gpu - cpu) / cpu
    assert np.median(relative) < 2e-3 and abs(gpu.sum() / cpu.sum() - 1) < 1e-3
    renderer.release()


@pytest.mark.parametrize("spec", ["builtin:studio", SUN])
def test_lighting_pass_keeps_the_energy_of_edges_and_a_small_sun(ctx, glossy, spec) -> None:
    env = EnvironmentMap.load(spec, size=256)
    renderer = glossy.renderer(ctx)
    renderer.set_environment(env)
    for rotation in ROTATIONS[:2]:
        renderer.lighting_pass(rotation)
        gpu = renderer.read_lighting().astype(np.float64)
        cpu = glossy.lighting(
            EnvironmentMap(env.image, env.layout, rotation=rotation).fisheye_radiance(glossy.calib)
        )
        # The GPU does not balance its gather as the CPU does (energy to 0.5 %, resample.py): what reaches
        # the measured texels agrees within a fraction of a percent (measured up to 0.09 %, the sun).
        assert abs(gpu.sum() / cpu.sum() - 1) < 3e-3, (spec, gpu.sum() / cpu.sum())
        # Texel by texel both are quadratures of edges (softboxes) and of a sun smaller than a texel: the
        # GPU's 2 x 2 cells (16 x 16 where they disagree) and the CPU's 3 x 3 jittered ones are 1.0 to
        # 2.6 % apart (L2 over texels). The CPU's is the coarser: against a 16 x 16 CPU gather it is off by
        # 0.5 to 2.9 %; a mirror under the sun below shows the GPU the closer to the converged integral.
        assert np.linalg.norm(gpu - cpu) / np.linalg.norm(cpu) < 0.04
    renderer.release()


# -- passes 2 and 3: the Haar transform and the gather ---------------------------------------------------


@pytest.mark.parametrize("dtype", [np.float32, np.float16])
def test_haar_and_gather_equal_the_cpu_reference_for_the_same_lighting(ctx, glossy, dtype) -> None:
    transport = full_transport(glossy.field, glossy.texels, glossy.transport.size, dtype)
    renderer = glossy.renderer(ctx, transport)
    renderer.set_environment(EnvironmentMap.load("builtin:studio", size=128))
    image = renderer.render(ROTATIONS[1], exposure_ev=1.5).astype(np.float64)
    lighting = renderer.read_lighting().astype(np.float64)
    size = transport.size
    light = lighting_image(lighting, glossy.texels, size)
    magnitude = haar_magnitudes(light)
    # Haar: each coefficient is log2 S levels of float32 sums of four values, so its rounding error is
    # at most about log2(S) u times the same sums taken over |l|.
    error = np.abs(renderer.read_coefficients() - haar2(light, axes=(0, 1)))
    coefficient_bound = 2 * math.log2(size) * U32 * magnitude
    assert np.all(error <= coefficient_bound), float((error / coefficient_bound).max())
    # Gather: a float32 running sum of n terms errs by about sqrt(n) u times the sum of |terms| (rounding
    # at random; n u at worst), on top of what the coefficients bring.
    expected = relight_transport(transport, lighting, glossy.texels) * 2**1.5
    values = np.abs(transport.values.astype(np.float64))
    coefficients = haar2(light, axes=(0, 1)).reshape(-1, 3)[transport.index]
    counts = np.diff(transport.offsets)
    pixel = np.repeat(np.arange(counts.size), counts)
    terms, carried = np.zeros((counts.size, 3)), np.zeros((counts.size, 3))
    np.add.at(terms, pixel, values * np.abs(coefficients))
    np.add.at(carried, pixel, values * coefficient_bound.reshape(-1, 3)[transport.index])
    tolerance = (8 * np.sqrt(counts)[:, None] * U32 * terms + carried) * 2**1.5
    error = np.abs(image - expected).reshape(-1, 3)
    assert np.all(error <= tolerance), float((error / tolerance).max())
    assert image.shape == (4, 6, 3) and image.min() > 0
    renderer.release()


def inverse_magnitudes(rows):
    """What bounds the inverse pixel-domain Haar pass's rounding and carries the rows' own: ``(Q, Q, 3)``
    non-negative row bounds pushed through the inverse transform with every sign made +."""
    out = np.asarray(rows, dtype=np.float64).copy()
    q, s = out.shape[0], 2
    while s <= q:
        h = s // 2
        total = (out[:h, :h] + out[:h, h:s] + out[h:s, :h] + out[h:s, h:s]) / 2
        out[:s, :s] = np.repeat(np.repeat(total, 2, axis=0), 2, axis=1)
        s *= 2
    return out


@pytest.mark.parametrize("scene", ["glossy", "mirror"])
def test_across_pixels_the_gpu_equals_the_cpu_reference(ctx, request, scene) -> None:
    scan: Scan = request.getfixturevalue(scene)
    size = scan.transport.size
    transport = compress_transport(scan.field, scan.texels, size, budget=None, across_pixels=True)
    assert transport.pixel_size == 8 and transport.row_count == 64
    assert np.diff(transport.offsets).max() > CHUNK_TERMS  # rows longer than a chunk: split and summed
    renderer = scan.renderer(ctx, transport)
    renderer.set_environment(EnvironmentMap.load("builtin:studio", size=128))
    image = renderer.render(ROTATIONS[0], exposure_ev=-0.5).astype(np.float64)
    lighting = renderer.read_lighting().astype(np.float64)
    expected = relight_transport(transport, lighting, scan.texels) * 2**-0.5
    # Each row: a float32 sum of its terms (chunks of 64, then the chunks), within ~sqrt(n) u of the sum
    # of |terms| (8 sqrt(n) u allowed, as for pixel rows) plus what the coefficients carry (log2 S
    # roundings each); the inverse pass adds 2 roundings a level of the same magnitudes.
    light = lighting_image(lighting, scan.texels, size)
    coefficients = haar2(light, axes=(0, 1)).reshape(-1, 3)[transport.index]
    carried = 2 * math.log2(size) * U32 * haar_magnitudes(light).reshape(-1, 3)[transport.index]
    counts = np.diff(transport.offsets)
    row = np.repeat(np.arange(counts.size), counts)
    values = np.abs(transport.values.astype(np.float64))
    terms, carry = np.zeros((counts.size, 3)), np.zeros((counts.size, 3))
    np.add.at(terms, row, values * np.abs(coefficients))
    np.add.at(carry, row, values * carried)
    q = transport.pixel_size
    bound_rows = (8 * np.sqrt(counts)[:, None] + 2 * math.log2(q)) * U32 * terms + carry
    tolerance = inverse_magnitudes(bound_rows.reshape(q, q, 3))[: scan.field.shape[0], : scan.field.shape[1]]
    error = np.abs(image - expected)
    assert np.all(error <= tolerance * 2**-0.5), float((error / tolerance).max())
    # and the CPU reference is the exact relight with the same lighting, to float32
    exact = scan.relit(lighting) * 2**-0.5
    np.testing.assert_allclose(expected, exact, rtol=1e-4, atol=1e-6 * expected.max())
    renderer.release()


def test_the_gate_blacks_the_pixels_no_light_reaches_as_the_cpu_does(ctx, glossy) -> None:
    """Under a 2-degree sun a truncated transport across pixels leaks light onto pixels that cannot see it;
    the lit-cell pass and the gate make them black on the GPU, and leave the others as they were."""
    size = glossy.transport.size
    env = EnvironmentMap.load(SUN, size=256)
    probe = glossy.renderer(ctx)
    probe.set_environment(env)
    probe.render(ROTATIONS[0])
    lighting = probe.read_lighting().astype(np.float64)
    probe.release()
    cells = texel_cells(glossy.texels, size, 4 * 6)
    lit = lit_cells(lighting, cells)
    assert 0 < lit.size <= GATE_CELLS
    field = glossy.field.copy()
    field[:, :3, np.isin(cells, lit)] = 0.0  # the scan's left half does not see the sun
    transport = compress_transport(field, glossy.texels, size, budget=800, across_pixels=True)
    assert not transport.nonnegative  # a processed field: the bounce subtraction leaves residue below 0
    images = []
    clamped = dataclasses.replace(transport, nonnegative=True)
    for kept in (transport, dataclasses.replace(transport, support=None), clamped):
        renderer = glossy.renderer(ctx, kept)
        renderer.set_environment(env)
        images.append(renderer.render(ROTATIONS[0]).astype(np.float64))
        np.testing.assert_array_equal(renderer.read_lighting(), lighting)  # the same lit cells
        renderer.release()
    gated, ungated, clamped_image = images
    assert gated.min() < 0
    np.testing.assert_array_equal(clamped_image, np.maximum(gated, 0.0))
    # the leak: 8 % of the lit half's peak at 800 terms a pixel (24 pixels)
    assert np.abs(ungated[:, :3]).max() > 0.01 * ungated[:, 3:].max()
    assert not gated[:, :3].any()
    assert gated[:, 3:].max() > 0
    np.testing.assert_array_equal(gated[:, 3:], ungated[:, 3:])
    cpu = relight_transport(transport, lighting, glossy.texels)
    assert not cpu[:, :3].any()
    np.testing.assert_allclose(gated, cpu, rtol=1e-4, atol=1e-6 * cpu.max())


# -- the whole frame against the exact relight -----------------------------------------------------------


@pytest.mark.parametrize(
    ("scene", "spec"), [("glossy", "builtin:studio"), ("glossy", SUN), ("mirror", "builtin:studio")]
)
def test_preview_agrees_with_the_exact_relight(ctx, request, scene, spec) -> None:
    scan: Scan = request.getfixturevalue(scene)
    env = EnvironmentMap.load(spec, size=256)
    renderer = scan.renderer(ctx)
    renderer.set_environment(env)
    for rotation in ROTATIONS:
        preview = renderer.render(rotation).astype(np.float64)
        exact = relight_dataset(scan.path, EnvironmentMap(env.image, env.layout, rotation=rotation))
        # measured: relative L2 <= 0.24 %, p95 <= 2.6 %, peaks within 0.17 %
        assert_floors(preview, exact, (scene, spec))
    renderer.release()


def sharp_lighting(scan: Scan, env: EnvironmentMap, rotation, texels) -> np.ndarray:
    """The lighting of ``texels`` (a mask over the scan's texels; 0 elsewhere) by a 48 x 48 gather: a
    converged quadrature (to ~0.3 %, the difference between the balanced and plain gathers), affordable
    for the few texels a sun lights."""
    domain = fisheye_domain(scan.calib)
    rows, cols = scan.texels[texels, 0], scan.texels[texels, 1]
    solid_angles = np.zeros(domain.shape)
    solid_angles[rows, cols] = domain.solid_angles[rows, cols]
    fine = resample_to_domain(
        env.image,
        env.layout,
        dataclasses.replace(domain, solid_angles=solid_angles),
        rotation=rotation,
        supersample=48,
        conserve_energy=False,
    )
    return scan.lighting(fine)


#: Turns that put the sun's glint on the 6 x 6 mirror scan (ROTATIONS leave it black there).
GLINTS = (
    euler_to_matrix(2.5, 0.6, 0),
    euler_to_matrix(2.0, 0, 0),
    euler_to_matrix(-3.0, 0.6, 0),
    euler_to_matrix(0, 0.6, 0),
)


def test_a_mirror_under_a_small_sun_matches_a_converged_gather(ctx, mirror) -> None:
    # A mirror ball's pixel sees a few texels, and the 2-degree sun is smaller than a texel (3 degrees
    # here): the image is only as good as each texel's share of the sun. Both the preview and the exact
    # relight are checked against a converged 48 x 48 quadrature. The exact relight's own gather (3 x 3
    # jittered cells, balanced) was 1.1 to 8 % from it here before it refined the sun's texels
    # (processing/envmap/compact_sources.py; 64 x 64 sub-samples there). Measured: the preview 0.10 to
    # 0.26 % (p95 <= 0.4 %), the exact relight 0.0002 to 0.52 % (the 48 x 48 reference's own spread).
    env = EnvironmentMap.load(SUN, size=256)
    renderer = mirror.renderer(ctx)
    renderer.set_environment(env)
    for rotation in GLINTS:
        preview = renderer.render(rotation).astype(np.float64)
        exact_lighting = mirror.lighting(
            EnvironmentMap(env.image, env.layout, rotation=rotation).fisheye_radiance(mirror.calib)
        )
        sunlit = (np.abs(exact_lighting).sum(axis=1) > 0) | (np.abs(renderer.read_lighting()).sum(axis=1) > 0)
        converged = mirror.relit(sharp_lighting(mirror, env, rotation, sunlit))
        assert_floors(preview, converged, "mirror under a 2-degree sun")
        exact = mirror.relit(exact_lighting)  # relight_dataset's sum, test_relight_dataset checks it is
        assert quality(exact, converged)["relative_l2"] < 0.01
    renderer.release()


# -- pass 4: tone mapping, and the frame in someone else's framebuffer ------------------------------------


@pytest.fixture(scope="module")
def ramp(ctx, glossy):
    """A 16 x 16 transport of one term each (the scaling coefficient) spanning 1e-4 to 30 in radiance."""
    rows = cols = 16
    size = glossy.transport.size
    values = np.geomspace(1e-4, 30, rows * cols * 3).reshape(-1, 3) * size / glossy.omega.sum()
    transport = PreviewTransport(
        rows,
        cols,
        size,
        np.arange(rows * cols + 1, dtype=np.int64),
        np.zeros(rows * cols, np.uint32),
        values.astype(np.float32),
    )
    renderer = glossy.renderer(ctx, transport)
    renderer.set_environment(EnvironmentMap.load("builtin:white", size=32))
    yield renderer
    renderer.release()


def _srgb(x):
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.clip(x, 0, 1) ** (1 / 2.4) - 0.055)


def _filmic(x):
    return _srgb(np.clip(x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14), 0, 1))


@pytest.mark.parametrize(
    ("curve", "formula"), [("linear", lambda x: x), ("srgb", _srgb), ("filmic", _filmic)]
)
def test_tone_curves_follow_their_formulas(ramp, curve, formula) -> None:
    linear = ramp.render(exposure_ev=-1.5, tonemap=curve).astype(np.float64)
    assert linear.min() > 1e-5 and linear.max() > 5  # the ramp covers the curves' toe and shoulder
    np.testing.assert_allclose(linear, ramp.render().astype(np.float64) * 2**-1.5, rtol=1e-6)
    ramp.render(exposure_ev=-1.5, tonemap=curve)
    expected = np.clip(formula(linear), 0, 1) * 255
    # The 8-bit target rounds to the nearest code; the GPU's pow is good to a few ulp.
    assert np.abs(ramp.read_display() - expected).max() <= 0.51
    if curve == "filmic":
        np.testing.assert_allclose(tonemap.filmic_encode(linear) * 255, expected, atol=1e-9)


def test_a_widget_framebuffer_gets_the_frame_upright_and_scaled(ctx, glossy) -> None:
    renderer = glossy.renderer(ctx)
    renderer.set_environment(EnvironmentMap.load("builtin:studio", size=64))
    renderer.render(ROTATIONS[0], tonemap="filmic")
    own = renderer.read_display()
    # A widget's framebuffer: larger, the image in a viewport at (5, 3), each scan pixel 3 x 3 pixels.
    target = ctx.simple_framebuffer((40, 20))
    target.clear(0.0, 0.0, 0.0, 1.0)
    renderer.tonemap_to(target, (5, 3, 18, 12), tonemap="filmic")
    pixels = np.frombuffer(target.read(components=3), np.uint8).reshape(20, 40, 3)[::-1]  # row 0 on top
    inside = pixels[20 - 3 - 12 : 20 - 3, 5 : 5 + 18]
    np.testing.assert_array_equal(inside, np.repeat(np.repeat(own, 3, axis=0), 3, axis=1))
    assert not pixels[: 20 - 15].any() and not pixels[:, :5].any()  # nothing outside the viewport
    renderer.release()
    ctx.detect_framebuffer(0).use()  # moderngl rebinds the bound framebuffer later: not a deleted one
    target.release()


# -- timings and refusals --------------------------------------------------------------------------------


def test_frame_timings_cover_every_pass(ctx, glossy) -> None:
    renderer = glossy.renderer(ctx)
    renderer.set_environment(EnvironmentMap.load("builtin:studio", size=64))
    timings = renderer.time_frame(ROTATIONS[0], repeats=2)
    passes = (timings.lighting_ms, timings.haar_ms, timings.gather_ms, timings.image_ms, timings.tonemap_ms)
    assert all(t > 0 for t in passes) and timings.frames_per_second == pytest.approx(1000 / timings.frame_ms)
    renderer.release()


def test_bad_use_is_refused_with_a_reason(ctx, glossy, monkeypatch) -> None:
    renderer = glossy.renderer(ctx)
    with pytest.raises(InputError, match=r"set_environment\(...\) before rendering"):
        renderer.render()
    renderer.set_environment(EnvironmentMap.load("builtin:white", size=16))
    with pytest.raises(InputError, match="tonemap: expected one of linear, srgb, filmic"):
        renderer.render(tonemap="aces")
    renderer.release()
    with pytest.raises(InputError, match="texels: a"):
        GlPreviewRenderer(ctx, glossy.transport, glossy.texels + 200, glossy.omega, glossy.calib)
    # a transport with more terms than one buffer texture addresses is refused, with what to do
    terms = glossy.transport.terms
    monkeypatch.setattr(GlFunctions, "max_texture_buffer_size", lambda self: terms - 1)
    refused = rf"{terms} terms exceed this GPU's limit of {terms - 1} .*fewer terms per pixel"
    with pytest.raises(InputError, match=refused):
        glossy.renderer(ctx)
    monkeypatch.undo()

    def no_egl(**_):
        raise OSError("libEGL.so.1: cannot open shared object file")

    monkeypatch.setattr(moderngl, "create_standalone_context", no_egl)
    with pytest.raises(
        GlUnavailableError, match=r"OpenGL 4.3 through EGL is not available: install Mesa's EGL"
    ):
        standalone_context()
