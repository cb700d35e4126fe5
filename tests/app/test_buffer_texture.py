"""Buffer textures through ctypes (app/preview/buffer_texture.py), on a real EGL context: what a shader
reads is the buffer, bit for bit, and what cannot be made says why."""

from __future__ import annotations

import numpy as np
import pytest

from dualstage.app.preview import buffer_texture
from dualstage.app.preview.buffer_texture import BufferTexture, GlFunctions
from dualstage.app.preview.shaders import shader_source
from dualstage.processing.errors import InputError

# each fragment x copies texel x of every format buffer_texture knows: R32UI, RG32UI, RGBA32UI (as float
# bits), RG32F and RGBA32F, padded to four components
READER = """#version 430 core
layout(binding = 2) uniform usamplerBuffer r_words;
layout(binding = 3) uniform usamplerBuffer rg_words;
layout(binding = 4) uniform usamplerBuffer words;
layout(binding = 5) uniform samplerBuffer pairs;
layout(binding = 6) uniform samplerBuffer quads;
layout(location = 0) out vec4 r_word;
layout(location = 1) out vec4 rg_word;
layout(location = 2) out vec4 word;
layout(location = 3) out vec4 pair;
layout(location = 4) out vec4 quad;
void main() {
    int x = int(gl_FragCoord.x);
    r_word = vec4(uintBitsToFloat(texelFetch(r_words, x).x), 0.0, 0.0, 0.0);
    rg_word = vec4(uintBitsToFloat(texelFetch(rg_words, x).xy), 0.0, 0.0);
    word = uintBitsToFloat(texelFetch(words, x));
    pair = vec4(texelFetch(pairs, x).xy, 0.0, 0.0);
    quad = texelFetch(quads, x);
}
"""
FORMATS = ((1, "u4"), (2, "u4"), (4, "u4"), (2, "f4"), (4, "f4"))


def test_a_shader_reads_each_buffer_bit_for_bit(ctx):
    assert set(FORMATS) == set(buffer_texture.FORMATS)  # every format the module offers is read here
    n = 257
    rng = np.random.default_rng(3)
    arrays = [rng.standard_normal((n, c)).astype(np.float32) for c, _ in FORMATS]
    gl = GlFunctions(ctx)
    buffers = [ctx.buffer(a.tobytes()) for a in arrays]  # the "u4" ones carry float bits
    views = [BufferTexture(ctx, gl, b, c, t) for b, (c, t) in zip(buffers, FORMATS, strict=True)]
    targets = [ctx.texture((n, 1), 4, dtype="f4") for _ in FORMATS]
    fbo = ctx.framebuffer(color_attachments=targets)
    program = ctx.program(vertex_shader=shader_source("fullscreen.vert"), fragment_shader=READER)
    draw = ctx.vertex_array(program, [])
    fbo.use()
    fbo.viewport = (0, 0, n, 1)
    for unit, view in enumerate(views, start=2):
        view.use(unit)
    draw.render(vertices=3)
    for array, target in zip(arrays, targets, strict=True):
        got = np.frombuffer(target.read(), dtype=np.float32).reshape(n, 4)[:, : array.shape[1]]
        assert np.array_equal(got.view(np.uint32), array.view(np.uint32))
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
