"""A moderngl buffer read in shaders through a buffer texture (``samplerBuffer``, ``usamplerBuffer``).

moderngl (5.x) has no buffer textures, so the four OpenGL calls they need go through ``ctypes``, loaded
by the same loader moderngl uses for the context (EGL's, GLX's, WGL's). Why they are worth it: the
preview's gather (``gather.frag``) reads each term and the lighting coefficient it points at. On Mesa
llvmpipe a ``texelFetch`` from a buffer texture is a plain indexed load, where a storage-buffer read and
a 2-D ``texelFetch`` cost address arithmetic and checks. Measured on the benchmark's 200 x 200 glossy
transport (6.4 M terms), the two versions alternating: the gather took 22 ms with both read as buffer
textures against 43-54 ms with the terms in a storage buffer and the lighting in a 2-D texture
(docs/preview.md).
"""

from __future__ import annotations

import ctypes
import ctypes.util
from collections.abc import Callable
from typing import Any

import moderngl

from dualstage.processing.errors import InputError

from .gl_context import GlUnavailableError

GL_TEXTURE_BUFFER = 0x8C2A
GL_MAX_TEXTURE_BUFFER_SIZE = 0x8C2B
GL_TEXTURE0 = 0x84C0
#: Internal formats by (components, dtype) as moderngl names them: one texel = that many 32-bit values.
# R32UI, RG32UI, RGBA32UI, RG32F, RGBA32F
FORMATS = {(1, "u4"): 0x8236, (2, "u4"): 0x823C, (4, "u4"): 0x8D70, (2, "f4"): 0x8230, (4, "f4"): 0x8814}

_uint, _int = ctypes.c_uint, ctypes.c_int
_SIGNATURES: dict[str, tuple[Any, ...]] = {
    "glGenTextures": (None, _int, ctypes.POINTER(_uint)),
    "glDeleteTextures": (None, _int, ctypes.POINTER(_uint)),
    "glBindTexture": (None, _uint, _uint),
    "glTexBuffer": (None, _uint, _uint, _uint),
    "glActiveTexture": (None, _uint),
    "glGetIntegerv": (None, _uint, ctypes.POINTER(_int)),
}


def _loader(ctx: moderngl.Context) -> Callable[[str], int]:
    """The function-pointer loader of ``ctx``'s own context (glcontext's ``load``), else the system GL
    library's exported symbols (glvnd's ``libOpenGL`` dispatches to whatever context is current)."""
    context = getattr(ctx.mglo, "_context", None)
    if context is not None and hasattr(context, "load"):
        return lambda name: int(context.load(name) or 0)
    path = ctypes.util.find_library("OpenGL") or ctypes.util.find_library("GL")
    if path is None:
        raise GlUnavailableError("OpenGL: found neither moderngl's function loader nor a system GL library")
    library = ctypes.CDLL(path)
    return lambda name: ctypes.cast(getattr(library, name, None) or 0, ctypes.c_void_p).value or 0


class GlFunctions:
    """The few OpenGL entry points moderngl does not wrap, for one context."""

    def __init__(self, ctx: moderngl.Context) -> None:
        load = _loader(ctx)
        self._calls: dict[str, Callable[..., None]] = {}
        for name, (result, *arguments) in _SIGNATURES.items():
            address = load(name)
            if not address:
                raise GlUnavailableError(
                    f"OpenGL: this context has no {name} (buffer textures need OpenGL 3.1)"
                )
            self._calls[name] = ctypes.CFUNCTYPE(result, *arguments)(address)

    def __call__(self, name: str, *arguments: object) -> None:
        self._calls[name](*arguments)

    def max_texture_buffer_size(self) -> int:
        """``GL_MAX_TEXTURE_BUFFER_SIZE``: the most texels one buffer texture addresses."""
        value = _int(0)
        self("glGetIntegerv", GL_MAX_TEXTURE_BUFFER_SIZE, ctypes.byref(value))
        return int(value.value)


class BufferTexture:
    """``buffer`` seen as a buffer texture of ``components`` 32-bit values a texel (``dtype`` "u4" or
    "f4"). It holds a reference to the buffer; ``release`` frees the texture name, not the buffer."""

    def __init__(
        self, ctx: moderngl.Context, gl: GlFunctions, buffer: moderngl.Buffer, components: int, dtype: str
    ) -> None:
        fmt = FORMATS.get((components, dtype))
        if fmt is None:
            raise InputError(f"buffer texture: no format for {components} x {dtype} (have {sorted(FORMATS)})")
        texels = buffer.size // (4 * components)
        limit = gl.max_texture_buffer_size()
        if texels > limit:
            raise InputError(  # callers with advice for their data check first (the renderer does)
                f"buffer texture: {texels} texels exceed this GPU's limit of {limit} "
                "(GL_MAX_TEXTURE_BUFFER_SIZE)"
            )
        self.ctx, self.gl, self.buffer, self.texels = ctx, gl, buffer, texels
        name = _uint(0)
        gl("glGenTextures", 1, ctypes.byref(name))
        self.glo = int(name.value)
        self.use(ctx.default_texture_unit)
        gl("glTexBuffer", GL_TEXTURE_BUFFER, fmt, buffer.glo)

    def use(self, unit: int) -> None:
        """Bind to texture unit ``unit`` (the shader's ``layout(binding = unit)``)."""
        self.gl("glActiveTexture", GL_TEXTURE0 + unit)
        self.gl("glBindTexture", GL_TEXTURE_BUFFER, self.glo)
        # moderngl selects its own unit before every binding it makes; leave its default one active anyway
        self.gl("glActiveTexture", GL_TEXTURE0 + self.ctx.default_texture_unit)

    def release(self) -> None:
        """Free the texture name (idempotent); the buffer stays its owner's."""
        if self.glo:
            name = _uint(self.glo)
            self.gl("glDeleteTextures", 1, ctypes.byref(name))
            self.glo = 0
