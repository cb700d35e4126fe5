"""The relighting preview's OpenGL view: the GPU preview while the environment turns, the exact relight
once it rests.

A ``QOpenGLWidget`` (OpenGL 4.3 core, which the renderer needs) that hands its own context to
``app.preview.gl_preview.GlPreviewRenderer`` and draws the tone-mapped relit image letterboxed into
itself. Drag with the left button to turn the environment as a turntable (``arcball.turntable_rotation``:
across about the world's up, up and down about the view's right), with Shift held when the drag starts
freely (the arcball); the arrow keys turn it about the view's up and right axes, Page Up/Down about the
view axis (Shift: 1 degree instead of 5). When the pose has
rested for ``PreviewView.refine_after_s``, ``exact_requested`` asks the window for the exact relight of
that pose; ``show_exact`` puts it in place of the preview, through the same tone curve, if the pose is
still the same. With the background off, scan pixels are darkened by the share of their beam that passed
the object (the matte; without one, those whose rays miss the object's bounding sphere are drawn black).
With it on and ``background_rays`` given, the scan pixels whose whole beam passed the object show the
environment at full resolution along their rays (``dualstage render --background sharp``), written into
the preview's relit image before its tone curve.
"""

from __future__ import annotations

import math
import time
from typing import Any

import moderngl
import numpy as np
from numpy.typing import NDArray
from PySide6.QtCore import QPoint, Qt, QTimer, Signal
from PySide6.QtGui import QKeyEvent, QMouseEvent, QSurfaceFormat
from PySide6.QtOpenGLWidgets import QOpenGLWidget
from PySide6.QtWidgets import QWidget

from dualstage.instrument.environment import EnvironmentMap

from ..models.arcball import drag_rotation, turntable_rotation
from ..models.preview_view import PreviewView
from ..preview.gl_context import wrap_current_context
from ..preview.gl_preview import GlPreviewRenderer

FloatArray = NDArray[np.float64]
KEYS = {
    Qt.Key.Key_Left: "left",
    Qt.Key.Key_Right: "right",
    Qt.Key.Key_Up: "up",
    Qt.Key.Key_Down: "down",
    Qt.Key.Key_PageUp: "ccw",
    Qt.Key.Key_PageDown: "cw",
}
MASK_VERTEX = """#version 430 core
void main() {
    vec2 corner = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(corner * 2.0 - 1.0, 0.0, 1.0);
}"""
#: Blends black over the scan pixels that see past the object (mask 0) when the background is off.
MASK_FRAGMENT = """#version 430 core
uniform sampler2D keep;
uniform ivec4 viewport;
out vec4 colour;
void main() {
    vec2 uv = (gl_FragCoord.xy - vec2(viewport.xy)) / vec2(viewport.zw);
    colour = vec4(0.0, 0.0, 0.0, 1.0 - texture(keep, uv).r);
}"""


def preview_format() -> QSurfaceFormat:
    """OpenGL 4.3 core, as the renderer's shaders are written for."""
    fmt = QSurfaceFormat()
    fmt.setVersion(4, 3)
    fmt.setProfile(QSurfaceFormat.OpenGLContextProfile.CoreProfile)
    return fmt


class QtPreviewGl(QOpenGLWidget):
    """See the module docstring. ``make_renderer(ctx)`` builds the renderer in the widget's context;
    ``foreground`` (R, C) is True where a scan pixel sees the object; ``coverage`` (R, C) how much of its
    beam the object covers (default: ``foreground``); ``background_rays`` (R, C, 3) the unit directions of
    the rays that see only the environment, NaN elsewhere (``models.preview_data``)."""

    exact_requested = Signal(int, object)  # revision, rotation (3, 3)
    frame_drawn = Signal(float)  # milliseconds of GPU work of the last preview frame
    pose_changed = Signal()

    def __init__(
        self,
        view: PreviewView,
        make_renderer: Any,
        environment: EnvironmentMap,
        foreground: NDArray[np.bool_],
        parent: QWidget | None = None,
        *,
        coverage: NDArray[np.float32] | None = None,
        background_rays: NDArray[np.float64] | None = None,
    ) -> None:
        super().__init__(parent)
        self.setObjectName("preview-gl")
        self.setFormat(preview_format())
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
        self.setMinimumSize(320, 320)
        self.view = view
        self._make_renderer = make_renderer
        self._environment = environment
        self._environment_dirty = True
        self.foreground = foreground
        self.coverage = foreground.astype(np.float32) if coverage is None else coverage
        self._sharp = None if background_rays is None else _SharpBackground(background_rays)
        self.renderer: GlPreviewRenderer | None = None
        self.ctx: moderngl.Context | None = None
        self.gl_error = ""
        self.exact: tuple[int, NDArray[np.float64]] | None = None  # revision, linear image (R, C, 3)
        self._drag_from: QPoint | None = None
        self._drag_free = False  # this drag turns by the arcball (Shift at the press), not as a turntable
        self.frames = 0
        self.last_frame_ms = 0.0
        self._timer = QTimer(self, interval=50)
        self._timer.timeout.connect(self._check_rest)
        self._timer.start()

    # --- GL -----------------------------------------------------------------------------------------
    def initializeGL(self) -> None:
        try:
            self.ctx = wrap_current_context()
            self.renderer = self._make_renderer(self.ctx)
        except Exception as exc:  # shown by the window: no GL 4.3, or a transport too large
            self.gl_error = str(exc)
            return
        self._mask_program = self.ctx.program(vertex_shader=MASK_VERTEX, fragment_shader=MASK_FRAGMENT)
        self._mask_draw = self.ctx.vertex_array(self._mask_program, [])
        keep = np.ascontiguousarray(self.coverage[::-1].astype(np.float32))
        self._keep = self.ctx.texture((keep.shape[1], keep.shape[0]), 1, keep.tobytes(), dtype="f4")
        self._keep.filter = (moderngl.NEAREST, moderngl.NEAREST)

    def viewport_rect(self) -> tuple[int, int, int, int]:
        """Where the relit image goes in the framebuffer (x, y, w, h, device pixels): letterboxed, square
        scan pixels."""
        ratio = self.devicePixelRatio()
        width, height = int(self.width() * ratio), int(self.height() * ratio)
        rows, cols = self.foreground.shape
        scale = min(width / cols, height / rows)
        w, h = max(1, int(cols * scale)), max(1, int(rows * scale))
        return (width - w) // 2, (height - h) // 2, w, h

    def paintGL(self) -> None:
        if self.renderer is None or self.ctx is None:
            return
        renderer, view = self.renderer, self.view
        fbo = self.ctx.detect_framebuffer(self.defaultFramebufferObject())
        fbo.use()
        self.ctx.clear(0.12, 0.12, 0.12, 1.0)
        if self._environment_dirty:
            renderer.set_environment(self._environment)
            self._environment_dirty = False
        exact = self.exact if self.exact is not None and self.exact[0] == view.revision else None
        started = time.perf_counter()
        if exact is not None:
            image = exact[1] * 2.0**view.exposure_ev
            rgba = np.zeros((*image.shape[:2], 4), dtype=np.float32)
            rgba[..., :3] = image[::-1]  # the texture's row 0 is the image's bottom
            renderer.relit_texture.write(np.ascontiguousarray(rgba).tobytes())
        else:
            renderer.draw(view.rotation, exposure_ev=view.exposure_ev)
            if view.background and self._sharp is not None:
                self._sharp.write(renderer, self._environment, view.rotation, view.exposure_ev)
        rect = self.viewport_rect()
        renderer.tonemap_to(fbo, rect, tonemap=view.tonemap)
        if not view.background:
            self.ctx.enable(moderngl.BLEND)
            self.ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
            fbo.viewport = rect
            self._keep.use(0)
            self._mask_program["keep"] = 0  # moderngl: program[name] = v sets the uniform's value
            self._mask_program["viewport"] = rect
            self._mask_draw.render(moderngl.TRIANGLES, vertices=3)
            self.ctx.disable(moderngl.BLEND)
        if exact is None:
            self.ctx.finish()  # the GPU's time for this frame, not just the time to queue it
            self.last_frame_ms = (time.perf_counter() - started) * 1000.0
            self.frames += 1
            self.frame_drawn.emit(self.last_frame_ms)

    # --- the scene ----------------------------------------------------------------------------------
    def set_environment(self, environment: EnvironmentMap) -> None:
        self._environment = environment
        self._environment_dirty = True
        self.exact = None
        self.view.requested_revision = -1  # a new map needs a new exact image
        self.view.set_rotation(self.view.rotation, time.monotonic())
        self.pose_changed.emit()
        self.update()

    def show_exact(self, revision: int, image: NDArray[np.float64]) -> bool:
        """The exact relight of ``revision`` (linear (R, C, 3), exposure 0) arrived; shown if current."""
        if not self.view.exact_ready(revision):
            return False
        self.exact = (revision, np.asarray(image, dtype=np.float64))
        self.update()
        return True

    def settings_changed(self) -> None:
        """Exposure, tone curve or background changed: redraw (the exact image stays valid)."""
        self.update()

    def turned(self) -> None:
        self.pose_changed.emit()
        self.update()

    def _check_rest(self) -> None:
        if self.view.exact_due(time.monotonic()) and self._drag_from is None:
            self.exact_requested.emit(self.view.exact_started(), self.view.rotation.copy())

    # --- input --------------------------------------------------------------------------------------
    def mousePressEvent(self, event: QMouseEvent) -> None:
        if event.button() == Qt.MouseButton.LeftButton:
            self._drag_from = event.position().toPoint()
            self._drag_free = bool(event.modifiers() & Qt.KeyboardModifier.ShiftModifier)
            self.setFocus()

    def mouseMoveEvent(self, event: QMouseEvent) -> None:
        if self._drag_from is None:
            return
        here = event.position().toPoint()
        rotation = drag_rotation if self._drag_free else turntable_rotation
        turn = rotation(
            (self._drag_from.x(), self._drag_from.y()),
            (here.x(), here.y()),
            (self.width(), self.height()),
            self.view.frame,
        )
        self._drag_from = here
        self.view.turn(turn, time.monotonic())
        self.turned()

    def mouseReleaseEvent(self, event: QMouseEvent) -> None:
        if event.button() == Qt.MouseButton.LeftButton:
            self._drag_from = None

    def keyPressEvent(self, event: QKeyEvent) -> None:
        key = KEYS.get(Qt.Key(event.key()))
        if key is None:
            super().keyPressEvent(event)
            return
        fine = bool(event.modifiers() & Qt.KeyboardModifier.ShiftModifier)
        self.view.key_turn(key, time.monotonic(), fine=fine)
        self.turned()


def frames_per_second(milliseconds: float) -> float:
    """The rate the GPU's frame time allows."""
    return 1000.0 / milliseconds if milliseconds > 0 and math.isfinite(milliseconds) else 0.0


class _SharpBackground:
    """The environment at full resolution along the rays that see only it, written into the renderer's
    relit image (RGBA float32, row 0 at the bottom) over the preview's blurred view of it."""

    def __init__(self, rays: NDArray[np.float64]) -> None:
        upright = rays[::-1]  # the texture's row 0 is the image's bottom
        self.where = np.nonzero(np.all(np.isfinite(upright), axis=-1))
        self.directions = np.ascontiguousarray(upright[self.where])

    def write(
        self,
        renderer: GlPreviewRenderer,
        environment: EnvironmentMap,
        rotation: NDArray[np.float64],
        exposure_ev: float,
    ) -> None:
        if self.directions.shape[0] == 0:
            return
        texture = renderer.relit_texture
        rows, cols = texture.height, texture.width
        rgba = np.frombuffer(texture.read(), dtype=np.float32).reshape(rows, cols, 4).copy()
        # The posed map is the environment turned by ``rotation``: L'(d) = L(rotation^T d).
        radiance = environment.radiance(self.directions @ np.asarray(rotation, dtype=np.float64))
        rgba[self.where[0], self.where[1], :3] = radiance * 2.0**exposure_ev
        texture.write(rgba.tobytes())
