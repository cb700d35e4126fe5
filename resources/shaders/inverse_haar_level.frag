#version 430 core
// One level of the inverse orthonormal 2-D Haar transform (processing/haar.inverse_haar2), over the scan's
// Q x Q pixel domain: drawn over the s x s scaling image it rebuilds from the (s/2) x (s/2) one and the
// three details of that level in the coefficient image (Mallat layout, texel y = row, x = col). At s = 2
// the scaling image is the coefficient image's [0, 0].
uniform sampler2D scaling_in;    // (s/2) x (s/2), the coarser level's output (unused at s = 2)
uniform sampler2D coefficients;  // Q x Q, the relit image's pixel-domain Haar coefficients
uniform int half_size;           // s / 2
out vec4 scaling_out;

void main() {
    ivec2 xy = ivec2(gl_FragCoord.xy);
    ivec2 block = xy / 2;
    int h = half_size;
    vec4 scaling = h == 1 ? texelFetch(coefficients, ivec2(0), 0) : texelFetch(scaling_in, block, 0);
    vec4 horizontal = texelFetch(coefficients, block + ivec2(h, 0), 0);
    vec4 vertical = texelFetch(coefficients, block + ivec2(0, h), 0);
    vec4 diagonal = texelFetch(coefficients, block + ivec2(h, h), 0);
    float sh = (xy.x & 1) == 0 ? 1.0 : -1.0;  // left column of the block: +, right: -
    float sv = (xy.y & 1) == 0 ? 1.0 : -1.0;  // top row: +, bottom: -
    scaling_out = 0.5 * (scaling + sh * horizontal + sv * vertical + sh * sv * diagonal);
}
