#version 430 core
// One level of the orthonormal 2-D Haar transform in processing/haar.py's Mallat layout. Drawn over the
// (s/2) x (s/2) blocks of the current s x s scaling image: block (i, j) = a b / c d at rows 2i, 2i+1 and
// columns 2j, 2j+1 (texel y = row, x = col). Its scaling goes to this pass's colour output (the next level's
// input, ping-pong) and its three details are stored at their places in the coefficient buffer (S x S,
// texel (x, y) at y * S + x; the gather reads it as a buffer texture); the last level (s = 2) stores its
// scaling at [0, 0] too.
uniform sampler2D scaling_in;  // the s x s scaling image (level 0: the lighting image)
layout(std430, binding = 0) writeonly buffer Coefficients { vec4 coefficients[]; };
uniform int size;              // S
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
    int at = block.y * size + block.x;
    coefficients[at + half_size] = (a - b + c - d) * 0.5;                    // horizontal
    coefficients[at + half_size * size] = (a + b - c - d) * 0.5;             // vertical
    coefficients[at + half_size * size + half_size] = (a - b - c + d) * 0.5;  // diagonal
    if (half_size == 1) coefficients[at] = scaling;
    scaling_out = scaling;
}
