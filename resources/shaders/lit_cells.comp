#version 430 core
// The support cells that hold a lit texel (processing/preview_support.lit_cells): one invocation a cell of
// side x side texels of the lighting image, appending its flat index (row * cells + col) to the list. The
// list's order is the scheduler's, which the gate does not depend on; beyond capacity only the count grows,
// and the gate then lets every pixel pass.
layout(local_size_x = 8, local_size_y = 8) in;
layout(std430, binding = 2) buffer Lit { uint lit_count; uint lit[]; };
uniform sampler2D lighting;  // S x S, radiance x sr (texel y = row, x = col)
uniform int side;            // texels a side of a cell
uniform int cells;           // cells a side of the domain
uniform uint capacity;       // entries of lit[]

void main() {
    ivec2 cell = ivec2(gl_GlobalInvocationID.xy);  // (col, row) of the cell
    if (cell.x >= cells || cell.y >= cells) {
        return;
    }
    bool any_lit = false;
    for (int i = 0; i < side; ++i) {
        for (int j = 0; j < side; ++j) {
            vec3 light = texelFetch(lighting, cell * side + ivec2(j, i), 0).rgb;
            any_lit = any_lit || any(greaterThan(light, vec3(0.0)));
        }
    }
    if (any_lit) {
        uint k = atomicAdd(lit_count, 1u);
        if (k < capacity) {
            lit[k] = uint(cell.y * cells + cell.x);
        }
    }
}
