"""The relighting preview's per-frame work on the GPU (OpenGL 4.3 through moderngl; no Qt).

Each frame runs these passes (shaders in ``resources/shaders``, each drawn as one viewport-filling
triangle):

1. **lighting** (``lighting.frag``) over the ``S x S`` Haar domain: at each measured fisheye texel the mean
   radiance of the rotated environment over the texel's footprint (``supersample`` x ``supersample`` cells
   through the fisheye model, each looked up in the mipmapped lat-long map at the level of its size;
   ``refine`` x ``refine`` where the cells disagree, ``source_refine`` x ``source_refine`` at the texels a
   first draw, ``source_mark.vert``, marks round the map's compact sources: ``source_points``), times its
   solid angle; zero elsewhere. A compute pass (``lit_cells.comp``) then lists the support cells holding a
   lit texel, for the gate in pass 4.
2. **Haar** (``haar_level.frag``), one draw per level: the lighting image's orthonormal 2-D Haar transform
   in ``processing.haar``'s Mallat layout (scaling images ping-pong, details stored into one buffer).
3. **gather** (``gather.frag`` then ``reduce.frag``): per transport row, the sparse dot product of its
   terms with those coefficients (both read as buffer textures: ``buffer_texture``), summed in chunks of
   at most ``CHUNK_TERMS`` terms (a coarse pixel-domain row has thousands) and the chunks then added up
   per row.
4. **image** (``inverse_haar_level.frag``, one draw per level, then ``arrange.frag``): the inverse Haar
   transform over the scan's ``Q x Q`` pixel domain (when the transport is transformed across pixels),
   times ``2 ** exposure_ev``, clamped at zero for a non-negative field, gated by the transport's support
   bits (a pixel none of whose support is lit is black: ``processing.preview_support``): the linear relit
   image (RGBA32F), upright.
5. **tone mapping** (``tonemap.frag``): linear clip, sRGB or filmic into an 8-bit target, this renderer's
   own or a widget's framebuffer.

This is ``processing.preview_transport.relight_transport`` with the lighting that ``relight_dataset`` gets
from ``EnvironmentMap.fisheye_radiance`` sampled on the GPU instead (without the CPU's energy balancing;
tests/app/test_gl_preview.py measures the difference). A ray that misses the object relights to the
environment in its direction, so the environment behind the object is already in the image; a backdrop
beyond the scan's edges is the widget's to draw.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, overload

import moderngl
import numpy as np
from numpy.typing import ArrayLike, NDArray

from dualstage.instrument.environment import EnvironmentMap
from dualstage.processing.errors import InputError
from dualstage.processing.fisheye import FisheyeCalibration
from dualstage.processing.preview_support import GATE_CELLS, cell_side, cells_across, support_words
from dualstage.processing.preview_transport import PreviewTransport
from dualstage.processing.rotation import check_rotation

from .buffer_texture import BufferTexture, GlFunctions
from .gpu_data import (
    coefficient_slots,
    lens_profile,
    min_texel_solid_angle,
    pack_terms,
    unrotated_latlong,
    weighted_latlong,
)
from .shaders import shader_source
from .source_points import inverse_lens_profile, source_points

#: Tone curves of ``tonemap.frag`` (its ``curve`` uniform).
TONEMAPS = {"linear": 0, "srgb": 1, "filmic": 2}
#: Radii at which the lens profile is tabulated for the lighting pass (linear interpolation between them
#: is good to ~1e-8 in cos phi).
LENS_SAMPLES = 4096
_NEAREST = (moderngl.NEAREST, moderngl.NEAREST)
#: What every pass turns off: each writes its target whole.
_STATE = moderngl.BLEND | moderngl.DEPTH_TEST | moderngl.CULL_FACE


@dataclass(frozen=True)
class FrameTimings:
    """Milliseconds per pass (each timed alone, ``ctx.finish()`` on both sides) and per whole frame (the
    five passes back to back, finished once); medians over the repeats."""

    lighting_ms: float
    haar_ms: float
    gather_ms: float
    image_ms: float
    tonemap_ms: float
    frame_ms: float

    @property
    def frames_per_second(self) -> float:
        return 1000.0 / self.frame_ms


class GlPreviewRenderer:
    """Relights a compressed transport under a rotated environment map, in ``ctx``.

    Parameters
    ----------
    ctx : moderngl.Context
        OpenGL 4.3 core (``gl_context.standalone_context()`` or ``wrap_current_context()``), current
        whenever the renderer is called.
    transport : PreviewTransport
        The scan's field as Haar coefficients over the ``S x S`` fisheye domain (rows: the ``Q x Q``
        pixel domain's coefficients, or the scan pixels).
    texels : ndarray of int, shape (N, 2)
        ``(row, col)`` fisheye pixel of each measured texel (``field/texels``).
    solid_angle : ndarray, shape (N,)
        Steradians of each texel (``field/solid_angle``).
    calibration : FisheyeCalibration
        The fisheye the field was processed in. The lighting pass needs each texel's footprint, not only
        its direction, and computes it from the lens model.
    supersample, refine, source_refine : int
        Cells per side of a texel in the lighting pass. A texel whose cells' radiance spreads by more than
        ``refine_spread`` of their mean (an edge) is integrated again with ``refine`` per side; one at a
        compact source (a sun: ``source_points``) with ``source_refine``. 2, 8 and 24 (the defaults): the
        sun's texels keep a mirror's glint under a 2-degree sun within 0.22 % of a converged gather
        (tests/app/test_gl_preview.py; 8 there: 1.35 %), and the horizon's and softboxes' rings of edge
        texels cost 8 x 8 cells instead of 24 x 24 (the lighting pass 12-16 against 18-22 ms under the sun
        and sky on llvmpipe at 256 px, 15 against 37 ms under the studio; docs/preview.md). 2 x 2 cells
        took 9.6 ms against 14.4 ms for 4 x 4.
    refine_spread : float
        See ``refine``.
    """

    def __init__(
        self,
        ctx: moderngl.Context,
        transport: PreviewTransport,
        texels: ArrayLike,
        solid_angle: ArrayLike,
        calibration: FisheyeCalibration,
        *,
        supersample: int = 2,
        refine: int = 8,
        refine_spread: float = 0.25,
        source_refine: int = 24,
    ) -> None:
        where = np.asarray(texels)
        omega = np.asarray(solid_angle, dtype=np.float32)
        size = transport.size
        if where.ndim != 2 or where.shape[1] != 2 or omega.shape != (where.shape[0],):
            raise InputError(
                f"texels (N, 2) and solid_angle (N,) must match, got {where.shape}, {omega.shape}"
            )
        inside = (where >= 0) & (where < (calibration.height, calibration.width)) & (where < size)
        if not inside.all():
            raise InputError("texels: a (row, col) lies outside the fisheye image or the Haar domain")
        cells = (supersample, refine, source_refine)
        if (
            size < 2
            or not 1 <= supersample <= min(refine, source_refine)
            or max(cells) > 64
            or not refine_spread >= 0
        ):
            raise InputError(
                f"preview: needs S >= 2 (got {size}), 1 <= supersample <= refine, source_refine <= 64 "
                f"(got {cells}) and refine_spread >= 0 (got {refine_spread})"
            )
        packed = pack_terms(transport)
        terms = packed.terms
        gl = GlFunctions(ctx)
        limit = gl.max_texture_buffer_size()
        if terms.shape[0] > limit:
            raise InputError(
                f"preview transport: {terms.shape[0]} terms exceed this GPU's limit of {limit} texels a "
                "buffer texture (GL_MAX_TEXTURE_BUFFER_SIZE); compress with fewer terms per pixel"
            )
        support = transport.support
        if support is not None and support.size > limit:
            raise InputError(
                f"preview transport: its {support.size} words of support bits exceed this GPU's limit of "
                f"{limit} texels a buffer texture (GL_MAX_TEXTURE_BUFFER_SIZE); scan fewer pixels"
            )
        self.ctx = ctx
        self.rows, self.cols, self.size = transport.rows, transport.cols, size
        self.pixel_size = transport.pixel_size
        # the rows' sums as an image: Q x Q Mallat layout, or the scan (texel y = row either way)
        self._row_shape = (self.pixel_size,) * 2 if self.pixel_size else (self.cols, self.rows)
        chunk_count = int(packed.chunks.shape[0])
        partial_width = max(1, min(4096, chunk_count))
        self._partial_shape = (partial_width, max(1, -(-chunk_count // partial_width)))
        self.texels = where.astype(np.int64)
        # a whole texel's width, radians (an equisolid lens gives every texel about the same solid angle)
        self._texel_width = math.sqrt(float(np.median(omega[omega > 0]))) if (omega > 0).any() else math.pi
        self._environment: moderngl.Texture | None = None
        self._environment_rotation = np.eye(3)

        def program(fragment: str) -> moderngl.Program:
            return ctx.program(
                vertex_shader=shader_source("fullscreen.vert"), fragment_shader=shader_source(fragment)
            )

        def texture(
            shape: tuple[int, int], components: int, data: bytes | None = None, dtype: str = "f4"
        ) -> moderngl.Texture:
            made = ctx.texture(shape, components, data, dtype=dtype)
            made.filter = _NEAREST
            return made

        def target(
            shape: tuple[int, int], dtype: str = "f4"
        ) -> tuple[moderngl.Texture, moderngl.Framebuffer]:
            made = texture(shape, 4, dtype=dtype)
            return made, ctx.framebuffer(color_attachments=[made])

        self._lighting, self._haar = program("lighting.frag"), program("haar_level.frag")
        self._gather, self._reduce = program("gather.frag"), program("reduce.frag")
        self._inverse, self._arrange = program("inverse_haar_level.frag"), program("arrange.frag")
        self._tonemap = program("tonemap.frag")
        self._lit_cells = ctx.compute_shader(shader_source("lit_cells.comp"))
        self._marks = ctx.program(
            vertex_shader=shader_source("source_mark.vert"), fragment_shader=shader_source("source_mark.frag")
        )
        self._mark_buffer: moderngl.Buffer | None = None
        self._mark_draw: moderngl.VertexArray | None = None
        self._draws = {
            p: ctx.vertex_array(p, [])
            for p in (
                self._lighting,
                self._haar,
                self._gather,
                self._reduce,
                self._inverse,
                self._arrange,
                self._tonemap,
            )
        }
        solid_angles = np.zeros((size, size), dtype=np.float32)  # [row, col] = texel (y, x)
        solid_angles[where[:, 0], where[:, 1]] = omega
        self._solid_angles = texture((size, size), 1, solid_angles.tobytes())
        self._lens_buffer = ctx.buffer(lens_profile(calibration, LENS_SAMPLES).tobytes())
        self._lens = BufferTexture(ctx, gl, self._lens_buffer, 2, "f4")
        inverse_lens, phi_max = inverse_lens_profile(calibration, LENS_SAMPLES)
        self._inverse_lens = texture((LENS_SAMPLES + 1, 1), 1, inverse_lens.tobytes())
        self._source_texture, self._source_fbo = target((size, size), "f1")
        # the lit cells' count and list (lit_cells.comp), and each pixel's support bits (one word if none)
        pixels = self.rows * self.cols
        self._cells = cells_across(size, pixels)
        self._lit = ctx.buffer(reserve=4 * (1 + GATE_CELLS))
        self._support = ctx.buffer(support.tobytes() if support is not None else bytes(4))
        self._support_texture = BufferTexture(ctx, gl, self._support, 1, "u4")
        self._chunks = ctx.buffer(packed.chunks.tobytes() if chunk_count else bytes(8))
        self._chunk_offsets = ctx.buffer(packed.chunk_offsets.tobytes())
        self._terms = ctx.buffer(terms.tobytes() if terms.size else bytes(16))
        self._term_texture = BufferTexture(ctx, gl, self._terms, 4, "u4")
        self.lighting_texture, self._lighting_fbo = target((size, size))
        self._scaling = [target((size // 2, size // 2)) for _ in range(2)]
        # the lighting's Haar coefficients, (S * S,) RGBA32F, flat [row * S + col]
        self._coefficients = ctx.buffer(reserve=size * size * 16)
        self._coefficient_texture = BufferTexture(ctx, gl, self._coefficients, 4, "f4")
        self._partials = target(self._partial_shape)
        self._row_sums = target(self._row_shape)
        self._pixel_levels = [target(self._row_shape) for _ in range(2 if self.pixel_size > 1 else 0)]
        self.relit_texture, self._relit_fbo = target((self.cols, self.rows))
        self.display_texture, self._display_fbo = target((self.cols, self.rows), "f1")
        self._set(
            self._lighting,
            fisheye=(calibration.cx, calibration.cy, calibration.radius),
            roll=(math.cos(calibration.roll), math.sin(calibration.roll)),
            lens_samples=LENS_SAMPLES,
            environment=0,
            solid_angles=1,
            supersample=supersample,
            refine=refine,
            refine_spread=float(refine_spread),
        )
        self._set(self._lighting, sources=3, source_refine=source_refine)
        self._set(
            self._marks,
            fisheye=(calibration.cx, calibration.cy, calibration.radius),
            roll=(math.cos(calibration.roll), math.sin(calibration.roll)),
            inverse_samples=LENS_SAMPLES,
            phi_max=phi_max,
            size=size,
            inverse_lens=0,
        )
        self._set(self._haar, scaling_in=0)
        self._set(self._gather, chunk_count=chunk_count, width=partial_width)
        self._set(self._reduce, partials=0, partial_width=partial_width, width=self._row_shape[0])
        self._set(self._inverse, scaling_in=0, coefficients=1)
        self._set(
            self._arrange,
            image=0,
            rows=self.rows,
            cols=self.cols,
            words=support_words(size, pixels),
            gate=support is not None,
            capacity=GATE_CELLS,
            nonnegative=transport.nonnegative,
        )
        self._set(
            self._lit_cells, lighting=0, side=cell_side(size, pixels), cells=self._cells, capacity=GATE_CELLS
        )
        self._set(self._tonemap, relit=0)

    @staticmethod
    def _set(program: moderngl.Program | moderngl.ComputeShader, **values: object) -> None:
        for name, value in values.items():
            if name in program:  # the GLSL compiler drops unused uniforms
                program[name] = value  # moderngl: sets the uniform's value

    def set_environment(self, env: EnvironmentMap) -> None:
        """Upload ``env`` as a mipmapped lat-long texture (once per map, not per frame).

        The map goes up without its rotation (a lat-long map as it is, other layouts resampled once);
        ``env.rotation`` is applied in the shader, before ``render``'s ``rotation``.
        """
        unrotated = unrotated_latlong(env)
        image = weighted_latlong(unrotated)
        h, w = image.shape[:2]
        limit = int(self.ctx.info.get("GL_MAX_TEXTURE_SIZE", 16384))
        if w > limit:
            raise InputError(f"environment map: {w} x {h} is wider than this GPU's {limit}-texel limit")
        if self._environment is not None:
            self._environment.release()
        texture = self.ctx.texture((w, h), 4, image.tobytes(), dtype="f4")
        texture.repeat_x, texture.repeat_y = True, False  # columns wrap round the azimuth; rows clamp
        texture.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        texture.build_mipmaps()
        self._environment = texture
        self._environment_rotation = env.rotation
        for made in (self._mark_draw, self._mark_buffer):
            if made is not None:
                made.release()
        self._mark_buffer = self._mark_draw = None
        points = source_points(unrotated, self._texel_width)
        if points.shape[0]:
            self._mark_buffer = self.ctx.buffer(points.tobytes())
            self._mark_draw = self.ctx.vertex_array(self._marks, [(self._mark_buffer, "3f", "direction")])
        self._set(
            self._lighting, map_size=(float(w), float(h)), min_pixel_solid_angle=min_texel_solid_angle((h, w))
        )

    # -- the passes -------------------------------------------------------------------------------------

    def lighting_pass(self, rotation: ArrayLike | None = None) -> None:
        """Pass 1: the lighting image (radiance x sr at the measured texels) into ``lighting_texture``."""
        if self._environment is None:
            raise InputError("preview: set_environment(...) before rendering")
        total = (np.eye(3) if rotation is None else check_rotation(rotation)) @ self._environment_rotation
        # GLSL fills a mat3 column by column, so total's rows become the columns: the matrix R^T = R^-1.
        to_map = tuple(float(x) for x in total.reshape(-1))
        self._lighting["to_map"] = to_map  # moderngl: program[name] = v sets the uniform's value
        self.ctx.disable(_STATE)
        # the texels round a compact source, marked for the fine integral
        self._source_fbo.use()
        self._source_fbo.viewport = (0, 0, self.size, self.size)
        self._source_fbo.clear()
        if self._mark_draw is not None:
            self._marks["to_map"] = to_map  # not read back from the driver each frame
            self._inverse_lens.use(0)
            self.ctx.enable(moderngl.PROGRAM_POINT_SIZE)
            self._mark_draw.render(moderngl.POINTS)
            self.ctx.disable(moderngl.PROGRAM_POINT_SIZE)
        self._lighting_fbo.use()
        self._lighting_fbo.viewport = (0, 0, self.size, self.size)
        self._environment.use(0)
        self._solid_angles.use(1)
        self._lens.use(6)
        self._source_texture.use(3)
        self._draws[self._lighting].render(moderngl.TRIANGLES, vertices=3)
        # the cells with a lit texel, for the gate (read by the image pass)
        self._lit.write(bytes(4))
        self._lit.bind_to_storage_buffer(2)
        self.lighting_texture.use(0)
        groups = -(-self._cells // 8)
        self._lit_cells.run(groups, groups)
        self.ctx.memory_barrier(moderngl.SHADER_STORAGE_BARRIER_BIT)

    def haar_pass(self) -> None:
        """Pass 2: the coefficient buffer = the lighting image's Haar transform, one draw per level."""
        self._coefficients.bind_to_storage_buffer(0)
        source, half, level = self.lighting_texture, self.size // 2, 0
        while half >= 1:
            texture, fbo = self._scaling[level % 2]
            fbo.use()
            fbo.viewport = (0, 0, half, half)
            source.use(0)
            self._haar["half_size"] = half
            self._draws[self._haar].render(moderngl.TRIANGLES, vertices=3)
            source, half, level = texture, half // 2, level + 1
        # the gather reads with texelFetch (and read_coefficients by copying) what the level passes stored
        self.ctx.memory_barrier(moderngl.TEXTURE_FETCH_BARRIER_BIT | moderngl.BUFFER_UPDATE_BARRIER_BIT)

    def gather_pass(self) -> None:
        """Pass 3: every transport row's dot product with the lighting's coefficients, by chunks, then
        summed per row into the row image."""
        partials, partial_fbo = self._partials
        partial_fbo.use()
        partial_fbo.viewport = (0, 0, *self._partial_shape)
        self._term_texture.use(4)
        self._coefficient_texture.use(5)
        self._chunks.bind_to_storage_buffer(0)
        self._draws[self._gather].render(moderngl.TRIANGLES, vertices=3)
        fbo = self._row_sums[1]
        fbo.use()
        fbo.viewport = (0, 0, *self._row_shape)
        partials.use(0)
        self._chunk_offsets.bind_to_storage_buffer(0)
        self._draws[self._reduce].render(moderngl.TRIANGLES, vertices=3)

    def image_pass(self, *, exposure_ev: float = 0.0) -> None:
        """Pass 4: the linear relit image (times ``2 ** exposure_ev``) into ``relit_texture``: the row
        image's inverse Haar transform over the pixel domain, one draw per level, then upright."""
        if not math.isfinite(exposure_ev):
            raise InputError(f"exposure: must be a finite number of EV, got {exposure_ev!r}")
        image = self._row_sums[0]
        if self.pixel_size > 1:
            self._row_sums[0].use(1)
            half, level = 1, 0
            while half < self.pixel_size:
                texture, fbo = self._pixel_levels[level % 2]
                fbo.use()
                fbo.viewport = (0, 0, 2 * half, 2 * half)
                image.use(0)
                self._inverse["half_size"] = half
                self._draws[self._inverse].render(moderngl.TRIANGLES, vertices=3)
                image, half, level = texture, 2 * half, level + 1
        self._relit_fbo.use()
        self._relit_fbo.viewport = (0, 0, self.cols, self.rows)
        image.use(0)
        self._support_texture.use(7)
        self._lit.bind_to_storage_buffer(2)
        self._arrange["scale"] = float(2.0**exposure_ev)
        self._draws[self._arrange].render(moderngl.TRIANGLES, vertices=3)

    def tonemap_to(
        self,
        framebuffer: moderngl.Framebuffer | None = None,
        viewport: tuple[int, int, int, int] | None = None,
        *,
        tonemap: str = "srgb",
    ) -> None:
        """Pass 5: the relit image tone mapped into ``framebuffer``'s ``viewport`` (x, y, width, height in
        pixels, nearest scan pixel, upright); by default into ``display_texture`` (RGBA8, one texel per scan
        pixel). A ``QOpenGLWidget`` passes ``ctx.detect_framebuffer()`` in ``paintGL`` and its viewport.
        """
        if tonemap not in TONEMAPS:
            raise InputError(f"tonemap: expected one of {', '.join(TONEMAPS)}, got {tonemap!r}")
        fbo = self._display_fbo if framebuffer is None else framebuffer
        self.ctx.disable(_STATE)  # a widget may leave blending on
        if viewport is None:
            view = (0, 0, self.cols, self.rows)
        else:
            x, y, width, height = viewport
            view = (int(x), int(y), int(width), int(height))
        fbo.use()
        fbo.viewport = view
        self.relit_texture.use(0)
        self._set(self._tonemap, viewport=view, curve=TONEMAPS[tonemap])
        self._draws[self._tonemap].render(moderngl.TRIANGLES, vertices=3)

    def draw(self, rotation: ArrayLike | None = None, *, exposure_ev: float = 0.0) -> None:
        """Passes 1 to 4: the relit image in ``relit_texture``, for ``tonemap_to`` (a widget's frame)."""
        self.lighting_pass(rotation)
        self.haar_pass()
        self.gather_pass()
        self.image_pass(exposure_ev=exposure_ev)

    # -- frames for headless use ------------------------------------------------------------------------

    def render(
        self, rotation: ArrayLike | None = None, *, exposure_ev: float = 0.0, tonemap: str = "srgb"
    ) -> NDArray[np.float32]:
        """One frame: the relit image ``(R, C, 3)`` float32, row 0 at the top, in the environment's
        radiance units times ``2 ** exposure_ev`` (``relight_dataset``'s scale), before tone mapping.

        The light at ``d`` moves to ``rotation @ env.rotation @ d``. The tone-mapped frame is left in
        ``display_texture`` (``read_display``).
        """
        self.draw(rotation, exposure_ev=exposure_ev)
        self.tonemap_to(tonemap=tonemap)
        return self._read(self._relit_fbo, (self.rows, self.cols), "f4")[::-1].copy()

    def read_display(self) -> NDArray[np.uint8]:
        """The last tone-mapped frame in ``display_texture``, ``(R, C, 3)`` uint8, row 0 at the top."""
        return self._read(self._display_fbo, (self.rows, self.cols), "f1")[::-1].copy()

    def read_source_marks(self) -> NDArray[np.bool_]:
        """The last lighting pass's texels at a compact source (integrated with ``source_refine`` cells),
        ``(S, S)`` bool, ``[row, col]``."""
        data = self._source_fbo.read(viewport=(0, 0, self.size, self.size), components=1, dtype="f1")
        return np.frombuffer(data, dtype=np.uint8).reshape(self.size, self.size) > 0

    def read_lighting(self) -> NDArray[np.float32]:
        """The last lighting pass at the texels, ``(N, 3)`` float32: radiance x sr (``relight_dataset``'s
        ``lighting``, sampled on the GPU)."""
        image = self._read(self._lighting_fbo, (self.size, self.size), "f4")  # [row, col]
        return image[self.texels[:, 0], self.texels[:, 1]].copy()

    def read_coefficients(self) -> NDArray[np.float32]:
        """The last Haar pass, ``(S, S, 3)`` float32 in ``processing.haar``'s layout (``[row, col]``),
        taken from the buffer's ``coefficient_slots`` order."""
        data = np.frombuffer(self._coefficients.read(), dtype=np.float32).reshape(-1, 4)
        return data[coefficient_slots(self.size), :3].reshape(self.size, self.size, 3)

    @overload
    @staticmethod
    def _read(
        fbo: moderngl.Framebuffer, shape: tuple[int, int], dtype: Literal["f4"]
    ) -> NDArray[np.float32]: ...
    @overload
    @staticmethod
    def _read(
        fbo: moderngl.Framebuffer, shape: tuple[int, int], dtype: Literal["f1"]
    ) -> NDArray[np.uint8]: ...
    @staticmethod
    def _read(
        fbo: moderngl.Framebuffer, shape: tuple[int, int], dtype: Literal["f4", "f1"]
    ) -> NDArray[np.float32] | NDArray[np.uint8]:
        data = fbo.read(viewport=(0, 0, shape[1], shape[0]), components=3, dtype=dtype)
        if dtype == "f4":
            return np.frombuffer(data, dtype=np.float32).reshape(*shape, 3)
        return np.frombuffer(data, dtype=np.uint8).reshape(*shape, 3)

    def time_frame(
        self, rotation: ArrayLike | None = None, *, repeats: int = 10, tonemap: str = "srgb"
    ) -> FrameTimings:
        """Honest timings: the GPU is drained (``ctx.finish()``) before every clock reading."""
        passes: tuple[Callable[[], None], ...] = (
            lambda: self.lighting_pass(rotation),
            self.haar_pass,
            self.gather_pass,
            self.image_pass,
            lambda: self.tonemap_to(tonemap=tonemap),
        )
        each = np.zeros((repeats, len(passes)))
        whole = np.zeros(repeats)
        for i in range(repeats):
            for k, run in enumerate(passes):
                self.ctx.finish()
                start = time.perf_counter()
                run()
                self.ctx.finish()
                each[i, k] = time.perf_counter() - start
            start = time.perf_counter()
            for run in passes:
                run()
            self.ctx.finish()
            whole[i] = time.perf_counter() - start
        lighting, haar, gather, image, tonemap_ms = (float(v) for v in np.median(each, axis=0) * 1e3)
        return FrameTimings(
            lighting_ms=lighting,
            haar_ms=haar,
            gather_ms=gather,
            image_ms=image,
            tonemap_ms=tonemap_ms,
            frame_ms=float(np.median(whole) * 1e3),
        )

    def release(self) -> None:
        """Free this renderer's GPU objects (not the context)."""
        pairs = (*self._scaling, self._partials, self._row_sums, *self._pixel_levels)
        own = (self._lighting_fbo, self._relit_fbo, self._display_fbo, *(fbo for _, fbo in pairs))
        if any(self.ctx.fbo is fbo for fbo in own):
            # moderngl rebinds the current framebuffer after making a new one: it must not be a deleted one
            self.ctx.detect_framebuffer(0).use()
        for obj in (
            *self._draws.values(),
            *self._draws,
            self._environment,
            self._solid_angles,
            self._lens,
            self._lens_buffer,
            self._inverse_lens,
            self._mark_draw,
            self._mark_buffer,
            self._marks,
            self._source_texture,
            self._source_fbo,
            self._lit_cells,
            self._lit,
            self._support_texture,
            self._support,
            self._chunks,
            self._chunk_offsets,
            self._term_texture,
            self._terms,
            self.lighting_texture,
            self._lighting_fbo,
            self._coefficient_texture,
            self._coefficients,
            self.relit_texture,
            self._relit_fbo,
            self.display_texture,
            self._display_fbo,
            *(o for pair in pairs for o in pair),
        ):
            if obj is not None:
                obj.release()
        self._environment = None
