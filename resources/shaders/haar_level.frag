#version 430 core
// One level of the orthonormal 2-D Haar transform in processing/haar.py's Mallat layout. Drawn over the
// (s/2) x (s/2) blocks of the current s x s scaling image: block (i, j) = a b / c d at rows 2i, 2i+1 and
// columns 2j, 2j+1 (texel y = row, x = col). Its scaling goes to this pass's colour output (the next level's
// input, ping-pong) and its three details are stored at their places in the coefficient image; the last
// level (s = 2) stores its scaling at [0, 0] too.
uniform sampler2D scaling_in;  // the s x s scaling image (level 0: the lighting image)
layout(rgba32f, binding = 0) uniform writeonly image2D coefficients;
uniform int half_size;         // s / 2
out vec4 scaling_out;

void main() {
    ivec2 block = ivec2(gl_FragCoord.xy);  // (j, i)
    ivec2 top_left = 2 * block;
    vec4 a = texelFetch(scaling_in, top_left, 0);
    vec4 b = texelFetch(scaling_in, top_left + ivec2(1, 0), 0);
    vec4 c = texelFetch(scaling_in, top_left + ivec2(0, 1), 0);
    vec4 d = texelFetch(scaling_in, top_left + ivec2(1, 1), 0);
    vec4 scaling = (a + b + c + d) * 0.5;
    imageStore(coefficients, block + ivec2(half_size, 0), (a - b + c - d) * 0.5);          // horizontal
    imageStore(coefficients, block + ivec2(0, half_size), (a + b - c - d) * 0.5);          // vertical
    imageStore(coefficients, block + ivec2(half_size, half_size), (a - b - c + d) * 0.5);  // diagonal
    if (half_size == 1) imageStore(coefficients, block, scaling);
    scaling_out = scaling;
}
