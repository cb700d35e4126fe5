#version 430 core
// One chunk of a transport row's terms: the sparse dot product of its coefficients with the lighting's Haar
// coefficients (processing/preview_transport.relight_transport). Rows are cut into chunks of at most a few
// dozen terms (app/preview/gpu_data.pack_terms) so that every fragment does about the same work: across
// pixels, a coarse row holds thousands of terms and a fine one a few. Chunk c = y * width + x.
// Each term is one uvec4 (index, r, g, b as float32 bits): one 16-byte load per term, measured 40 % faster
// on llvmpipe than 12-byte terms with float16 values. Terms and coefficients are read through buffer
// textures: on llvmpipe a buffer texelFetch is a plain indexed load, twice as fast here as a storage-buffer
// term with a 2-D texture's coefficient (app/preview/buffer_texture.py).
layout(std430, binding = 0) readonly buffer Chunks { uvec2 chunks[]; };  // [start, end) in terms
layout(binding = 4) uniform usamplerBuffer terms;        // (T,) uvec4
layout(binding = 5) uniform samplerBuffer coefficients;  // (S * S,) the lighting's Haar coefficients, flat
uniform int chunk_count;
uniform int width;               // of this pass's target
out vec4 partial;

void main() {
    ivec2 xy = ivec2(gl_FragCoord.xy);
    int c = xy.y * width + xy.x;
    vec3 sum = vec3(0.0);
    if (c < chunk_count) {
        uvec2 span = chunks[c];
        for (uint k = span.x; k < span.y; ++k) {
            uvec4 term = texelFetch(terms, int(k));
            vec3 l = texelFetch(coefficients, int(term.x)).rgb;
            sum += uintBitsToFloat(term.yzw) * l;
        }
    }
    partial = vec4(sum, 1.0);
}
