#version 430 core
// The lighting image over the S x S Haar domain (fragment (x, y) = texel (col, row), so the image read back
// is indexed [row, col]): at each measured fisheye texel, the mean radiance of the rotated environment over
// the lighting directions the texel sees, times its solid angle (relight_dataset's `lighting`); 0 elsewhere.
//
// The texel is split into supersample x supersample cells (2 x 2 by default: each looked up at its own
// size's mip level, so the map's box filter does the rest of the averaging). Each cell's centre becomes its lighting direction
// through the fisheye model of processing/fisheye.py (equisolid with the radial correction, tabulated in
// `lens`; roll; the camera at the top pole), is rotated into the map's frame (L'(d) = L(R^-1 d)) and looks
// the lat-long map up at the mip level where one map texel is as large as a cell (one level per texel, from
// its centre), as processing/envmap/resample.py's gather does. The map holds (L w, w), w the row's solid-angle
// weight, and its mipmaps are box filters, so rgb / a is the solid-angle-weighted mean radiance around the
// point, as the CPU's pyramid gives. Cells are weighted by their solid angle; cells past the image circle
// (a texel cut by the rim) count for nothing. A texel whose cells disagree by more than refine_spread of
// their mean (an edge) is integrated again with refine x refine cells, and one that source_mark.vert marked
// (at a compact source: a sun smaller than the texel) with source_refine x source_refine, so that a
// 2-degree sun keeps its share of every texel it touches. Few texels either way, so it costs little.
const float PI = 3.14159265358979;

uniform vec3 fisheye;                 // cx, cy, radius (pixels)
uniform vec2 roll;                    // (cos, sin) of the camera roll
// The lens's radial profile at lens_samples + 1 radii r = k / lens_samples of the image circle:
// (cos phi, steradians per unit normalised image area), from processing.fisheye; read with linear
// interpolation done here in float (texture filtering may quantise its weights).
layout(binding = 6) uniform samplerBuffer lens;
uniform int lens_samples;
uniform mat3 to_map;                  // R^-1 = R^T: world direction -> the map's frame
uniform sampler2D environment;        // lat-long, rgba = (L w, w), mipmapped
uniform vec2 map_size;                // (W, H) of level 0
uniform float min_pixel_solid_angle;  // floor of a map texel's steradians (the poles)
uniform sampler2D solid_angles;       // S x S: steradians of each measured texel, 0 elsewhere
uniform int supersample;              // cells per side of a texel
uniform int refine;                   // cells per side where they disagree
uniform float refine_spread;          // by more than this fraction of their mean
// Texels at a compact source (a sun: source_mark.vert marks them, 1 in r) are integrated with source_refine
// x source_refine cells straight away.
uniform sampler2D sources;
uniform int source_refine;

out vec4 lighting;

vec2 lens_at(float r) {
    float x = r * float(lens_samples);
    int k = min(int(x), lens_samples - 1);
    return mix(texelFetch(lens, k).xy, texelFetch(lens, k + 1).xy, x - float(k));
}

// The lighting direction seen at normalised image point uv (|uv| = r) whose camera ray is at phi from the
// optical axis: the ray (sin phi cos psi, sin phi sin psi, -cos phi), psi = atan2(v, u) + roll, meets the
// wall at 2 phi from the nadir, d = (sin 2phi cos psi, sin 2phi sin psi, -cos 2phi).
vec3 direction(vec2 uv, float cos_phi) {
    float r = length(uv);
    vec2 azimuth = r > 0.0 ? uv / r : vec2(1.0, 0.0);
    azimuth = vec2(roll.x * azimuth.x - roll.y * azimuth.y, roll.y * azimuth.x + roll.x * azimuth.y);
    float sin_phi = sqrt(max(1.0 - cos_phi * cos_phi, 0.0));
    return vec3(2.0 * sin_phi * cos_phi * azimuth, 1.0 - 2.0 * cos_phi * cos_phi);
}

// The texel's light integrated over n x n cells: (solid-angle-weighted sum of radiance, summed weight), and
// the spread of the cells' radiance (largest minus smallest, in the brightest channel).
struct Integral { vec3 sum; float total; float spread; };

Integral integrate(vec2 texel, int n) {
    // One mip level for the whole texel, from its centre: the cells' and the map texels' sizes change
    // little across one fisheye texel.
    vec2 centre = vec2(texel.y + 0.5 - fisheye.x, fisheye.y - texel.x - 0.5) / fisheye.z;
    vec2 profile = lens_at(min(length(centre), 1.0));
    float cell = profile.y / (fisheye.z * fisheye.z * float(n * n));
    vec3 d = to_map * direction(centre, profile.x);
    float map_texel = (2.0 * PI * PI / (map_size.x * map_size.y)) * sqrt(max(1.0 - d.z * d.z, 0.0));
    float level = max(0.5 * log2(cell / max(map_texel, min_pixel_solid_angle)), 0.0);
    Integral result = Integral(vec3(0.0), 0.0, 0.0);
    vec3 low = vec3(1e38), high = vec3(-1e38);
    for (int a = 0; a < n; ++a) {
        for (int b = 0; b < n; ++b) {
            vec2 uv = vec2(texel.y + (float(b) + 0.5) / float(n) - fisheye.x,
                           fisheye.y - texel.x - (float(a) + 0.5) / float(n)) / fisheye.z;
            float r = length(uv);
            if (r > 1.0) continue;  // past the image circle: a texel cut by the rim
            profile = lens_at(r);
            d = to_map * direction(uv, profile.x);
            // lat-long: u = atan2(x, y) / 2 pi mod 1, v = acos(z) / pi, row 0 the zenith
            vec2 map_uv = vec2(fract(atan(d.x, d.y) / (2.0 * PI)), acos(clamp(d.z, -1.0, 1.0)) / PI);
            vec4 look = textureLod(environment, map_uv, level);
            if (look.a <= 0.0) continue;
            vec3 radiance = look.rgb / look.a;
            result.sum += profile.y * radiance;  // cells weighted by their solid angle
            result.total += profile.y;
            low = min(low, radiance);
            high = max(high, radiance);
        }
    }
    result.spread = result.total > 0.0 ? max(max(high.r - low.r, high.g - low.g), high.b - low.b) : 0.0;
    return result;
}

void main() {
    ivec2 xy = ivec2(gl_FragCoord.xy);
    float solid_angle = texelFetch(solid_angles, xy, 0).r;
    if (solid_angle <= 0.0) {
        lighting = vec4(0.0);
        return;
    }
    vec2 texel = vec2(xy.yx);  // (row, col) of the texel's top-left corner
    Integral light = integrate(texel, supersample);
    // A texel whose cells disagree holds an edge: integrate it again, finer; one at a compact source (a sun,
    // marked by source_mark.vert), finer still.
    vec3 mean = light.total > 0.0 ? light.sum / light.total : vec3(0.0);
    bool source = texelFetch(sources, xy, 0).r > 0.0;
    if (source || (refine > supersample && light.spread > refine_spread * max(max(mean.r, mean.g), mean.b))) {
        light = integrate(texel, source ? source_refine : refine);
    }
    lighting = vec4(light.total > 0.0 ? light.sum / light.total * solid_angle : vec3(0.0), 0.0);
}
