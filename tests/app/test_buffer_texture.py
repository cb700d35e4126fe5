"""Buffer textures through ctypes (app/preview/buffer_texture.py), on a real EGL context: what a shader
reads is the buffer, bit for bit, and what cannot be made says why."""

from __future__ import annotations

import numpy as np
import pytest

from dualstage.app.preview.buffer_texture import BufferTexture, GlFunctions
from dualstage.app.preview.gl_context import GlUnavailableError, standalone_context
from dualstage.app.preview.shaders import shader_source
from dualstage.processing.errors import InputError

# each fragment x copies texel x of three buffer textures: RGBA32UI (as float bits), RGBA32F and RG32F
READER = """#version 430 core
layout(binding = 4) uniform usamplerBuffer words;
layout(binding = 5) uniform samplerBuffer quads;
layout(binding = 6) uniform samplerBuffer pairs;
layout(location = 0) out vec4 word;
layout(location = 1) out vec4 quad;
layout(location = 2) out vec4 pair;
void main() {
    int x = int(gl_FragCoord.x);
    word = uintBitsToFloat(texelFetch(words, x));
    quad = texelFetch(quads, x);
    pair = vec4(texelFetch(pairs, x).xy, 0.0, 0.0);
}
"""


@pytest.fixture(scope="module")
def ctx():
    try:
        context = standalone_context()
    except GlUnavailableError as exc:
        pytest.skip(str(exc))
    yield context
    context.release()


def test_a_shader_reads_each_buffer_bit_for_bit(ctx):
    n = 257
    rng = np.random.default_rng(3)
    words = rng.standard_normal((n, 4)).astype(np.float32)  # uploaded as their uint32 bits
    quads = rng.standard_normal((n, 4)).astype(np.float32)
    pairs = rng.standard_normal((n, 2)).astype(np.float32)
    gl = GlFunctions(ctx)
    buffers = [ctx.buffer(a.tobytes()) for a in (words.view(np.uint32), quads, pairs)]
    formats = ((4, "u4"), (4, "f4"), (2, "f4"))
    views = [BufferTexture(ctx, gl, b, c, t) for b, (c, t) in zip(buffers, formats, strict=True)]
    targets = [ctx.texture((n, 1), 4, dtype="f4") for _ in range(3)]
    fbo = ctx.framebuffer(color_attachments=targets)
    program = ctx.program(vertex_shader=shader_source("fullscreen.vert"), fragment_shader=READER)
    draw = ctx.vertex_array(program, [])
    fbo.use()
    fbo.viewport = (0, 0, n, 1)
    for unit, view in zip((4, 5, 6), views, strict=True):
        view.use(unit)
    draw.render(vertices=3)
    got = [np.frombuffer(t.read(), dtype=np.float32).reshape(n, 4) for t in targets]
    assert np.array_equal(got[0].view(np.uint32), words.view(np.uint32))
    assert np.array_equal(got[1], quads)
    assert np.array_equal(got[2][:, :2], pairs)
    assert ctx.error == "GL_NO_ERROR"
    for obj in (draw, program, fbo, *targets, *views, *buffers):
        obj.release()
    views[0].release()  # twice is harmless


def test_too_many_texels_and_unknown_formats_are_refused_with_the_reason(ctx, monkeypatch):
    gl = GlFunctions(ctx)
    assert gl.max_texture_buffer_size() >= 65536  # OpenGL 3.1's minimum
    buffer = ctx.buffer(reserve=64 * 16)
    monkeypatch.setattr(gl, "max_texture_buffer_size", lambda: 63)
    limit = r"64 texels exceed this GPU's limit of 63 \(GL_MAX_TEXTURE_BUFFER_SIZE\)"
    with pytest.raises(InputError, match=limit):
        BufferTexture(ctx, gl, buffer, 4, "f4")
    with pytest.raises(InputError, match="no format for 3 x f4"):
        BufferTexture(ctx, gl, buffer, 3, "f4")
    buffer.release()
    assert ctx.error == "GL_NO_ERROR"
