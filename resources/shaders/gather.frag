#version 430 core
// The relit scan pixel: the sparse dot product of its transport coefficients with the lighting's Haar
// coefficients (processing/preview_transport.relight_transport). Pixel p = row * cols + col, row 0 at the
// top of the image: framebuffer y = rows - 1 - row, so the image is upright on screen.
// Each term is one uvec4 (index, r, g, b as float32 bits): one 16-byte load per term, measured 40 % faster
// on llvmpipe than 12-byte terms with float16 values.
layout(std430, binding = 0) readonly buffer Offsets { uint offsets[]; };
layout(std430, binding = 1) readonly buffer Terms { uvec4 terms[]; };
uniform sampler2D coefficients;  // S x S, the lighting's Haar coefficients
uniform int size_shift;          // log2 S
uniform ivec2 scan_shape;        // (rows, cols)
uniform float scale;             // 2^EV
out vec4 relit;

void main() {
    ivec2 xy = ivec2(gl_FragCoord.xy);
    int p = (scan_shape.x - 1 - xy.y) * scan_shape.y + xy.x;
    uint mask = (1u << uint(size_shift)) - 1u;
    vec3 sum = vec3(0.0);
    for (uint k = offsets[p], end = offsets[p + 1]; k < end; ++k) {
        uvec4 term = terms[k];
        vec3 c = texelFetch(coefficients, ivec2(term.x & mask, term.x >> uint(size_shift)), 0).rgb;
        sum += uintBitsToFloat(term.yzw) * c;
    }
    relit = vec4(sum * scale, 1.0);
}
