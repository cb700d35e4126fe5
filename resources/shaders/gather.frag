#version 430 core
// One chunk of a transport row's terms: the sparse dot product of its coefficients with the lighting's Haar
// coefficients (processing/preview_transport.relight_transport). Rows are cut into chunks of at most a few
// dozen terms (app/preview/gpu_data.pack_terms) so that every fragment does about the same work: across
// pixels, a coarse row holds thousands of terms and a fine one a few. Chunk c = y * width + x.
// Each term is one uvec4 (index, r, g, b as float32 bits): one 16-byte load per term, measured 40 % faster
// on llvmpipe than 12-byte terms with float16 values.
layout(std430, binding = 0) readonly buffer Chunks { uvec2 chunks[]; };  // [start, end) in terms
layout(std430, binding = 1) readonly buffer Terms { uvec4 terms[]; };
uniform sampler2D coefficients;  // S x S, the lighting's Haar coefficients
uniform int size_shift;          // log2 S
uniform int chunk_count;
uniform int width;               // of this pass's target
out vec4 partial;

void main() {
    ivec2 xy = ivec2(gl_FragCoord.xy);
    int c = xy.y * width + xy.x;
    uint mask = (1u << uint(size_shift)) - 1u;
    vec3 sum = vec3(0.0);
    if (c < chunk_count) {
        uvec2 span = chunks[c];
        for (uint k = span.x; k < span.y; ++k) {
            uvec4 term = terms[k];
            vec3 l = texelFetch(coefficients, ivec2(term.x & mask, term.x >> uint(size_shift)), 0).rgb;
            sum += uintBitsToFloat(term.yzw) * l;
        }
    }
    partial = vec4(sum, 1.0);
}
