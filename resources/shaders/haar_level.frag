#version 430 core
// One level of processing/haar.py's orthonormal 2-D Haar transform (its Mallat layout, stored by slot).
// Drawn over the (s/2) x (s/2) blocks of the current s x s scaling image: block (i, j) = a b / c d at rows
// 2i, 2i+1 and columns 2j, 2j+1 (texel y = row, x = col). Its scaling goes to this pass's colour output
// (the next level's input, ping-pong). Its three details go to the coefficient buffer (S x S slots, which
// the gather reads as a buffer texture) at their slots of app/preview/gpu_data.coefficient_slots: the
// level's positions in Morton order from slot h^2 (h = s / 2), the three details of a position side by
// side, so that a transport row's terms share cache lines. The last level (s = 2) stores its scaling at
// slot 0.
uniform sampler2D scaling_in;  // the s x s scaling image (level 0: the lighting image)
layout(std430, binding = 0) writeonly buffer Coefficients { vec4 coefficients[]; };
uniform int half_size;         // s / 2
out vec4 scaling_out;

uint spread(uint v) {  // the low 16 bits of v to the even bit positions
    v = (v | (v << 8u)) & 0x00FF00FFu;
    v = (v | (v << 4u)) & 0x0F0F0F0Fu;
    v = (v | (v << 2u)) & 0x33333333u;
    return (v | (v << 1u)) & 0x55555555u;
}

void main() {
    ivec2 block = ivec2(gl_FragCoord.xy);  // (j, i)
    ivec2 top_left = 2 * block;
    vec4 a = texelFetch(scaling_in, top_left, 0);
    vec4 b = texelFetch(scaling_in, top_left + ivec2(1, 0), 0);
    vec4 c = texelFetch(scaling_in, top_left + ivec2(0, 1), 0);
    vec4 d = texelFetch(scaling_in, top_left + ivec2(1, 1), 0);
    vec4 scaling = (a + b + c + d) * 0.5;
    int at = half_size * half_size + 3 * int((spread(uint(block.y)) << 1u) | spread(uint(block.x)));
    coefficients[at] = (a - b + c - d) * 0.5;      // horizontal
    coefficients[at + 1] = (a + b - c - d) * 0.5;  // vertical
    coefficients[at + 2] = (a - b - c + d) * 0.5;  // diagonal
    if (half_size == 1) coefficients[0] = scaling;
    scaling_out = scaling;
}
