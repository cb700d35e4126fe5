#version 430 core
// The relit image upright, exposed and gated: texel y = row of the pass before (row 0 first) becomes
// framebuffer y = rows - 1 - row (row 0 at the top on screen), times 2^EV. With the gate on
// (processing/preview_support), a scan pixel none of whose support cells is in the frame's lit list
// (lit_cells.comp) is black, as it is exactly; with more lit cells than the list holds every pixel passes.
// Clamped at zero only for a field with no negative value (PreviewTransport.nonnegative): a measured field's
// noise is negative as often as positive, and so is the exact relight's.
layout(std430, binding = 2) readonly buffer Lit { uint lit_count; uint lit[]; };
layout(binding = 7) uniform usamplerBuffer support;  // (rows * cols * words,) each pixel's support bits
uniform sampler2D image;
uniform int rows;
uniform int cols;
uniform int words;            // uint32 words of one pixel's bits
uniform bool gate;            // the transport has support bits
uniform bool nonnegative;     // clamp at zero
uniform uint capacity;        // entries of lit[]
uniform float scale;          // 2^EV
out vec4 relit;

void main() {
    ivec2 xy = ivec2(gl_FragCoord.xy);
    int row = rows - 1 - xy.y;
    bool on = true;
    uint count = lit_count;
    if (gate && count <= capacity) {
        on = false;
        int first = (row * cols + xy.x) * words;
        for (uint i = 0u; i < count && !on; ++i) {
            uint cell = lit[i];
            uint bits = texelFetch(support, first + int(cell >> 5u)).r;
            on = ((bits >> (cell & 31u)) & 1u) != 0u;
        }
    }
    vec3 light = on ? texelFetch(image, ivec2(xy.x, row), 0).rgb * scale : vec3(0.0);
    relit = vec4(nonnegative ? max(light, vec3(0.0)) : light, 1.0);
}
