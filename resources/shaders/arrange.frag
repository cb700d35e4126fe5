#version 430 core
// The relit image upright and exposed: texel y = row of the pass before (row 0 first) becomes framebuffer
// y = rows - 1 - row (row 0 at the top on screen), times 2^EV.
uniform sampler2D image;
uniform int rows;
uniform float scale;  // 2^EV
out vec4 relit;

void main() {
    ivec2 xy = ivec2(gl_FragCoord.xy);
    relit = vec4(texelFetch(image, ivec2(xy.x, rows - 1 - xy.y), 0).rgb * scale, 1.0);
}
