#version 430 core
// Each transport row's sum: the partial sums of its chunks (gather.frag), which are consecutive. Row
// m = y * width + x: a pixel-domain coefficient (texel y = row, x = col of the Q x Q Mallat layout), or a
// scan pixel row * cols + col (y = row) when the transport has one row per pixel.
layout(std430, binding = 0) readonly buffer ChunkOffsets { uint chunk_offsets[]; };  // (M + 1,)
uniform sampler2D partials;
uniform int partial_width;
uniform int width;
out vec4 row_sum;

void main() {
    ivec2 xy = ivec2(gl_FragCoord.xy);
    int m = xy.y * width + xy.x;
    uint pw = uint(partial_width);
    vec3 sum = vec3(0.0);
    for (uint c = chunk_offsets[m], end = chunk_offsets[m + 1]; c < end; ++c) {
        sum += texelFetch(partials, ivec2(c % pw, c / pw), 0).rgb;
    }
    row_sum = vec4(sum, 1.0);
}
