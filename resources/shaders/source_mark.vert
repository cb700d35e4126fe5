#version 430 core
// One point of a compact source's footprint (app/preview/source_points.py): rotated into the world and
// projected through the fisheye model onto the S x S lighting domain, where it is drawn 3 x 3 texels wide:
// its texel and the eight round it are marked for lighting.frag's fine integral. A point past the image
// circle is clipped.
in vec3 direction;   // unit, the map's own frame
uniform mat3 to_map;                  // R^-1: world -> map, so R d = d * to_map
uniform vec3 fisheye;                 // cx, cy, radius (pixels)
uniform vec2 roll;                    // (cos, sin) of the camera roll
// The lens inverted: normalised image radius at phi = k / inverse_samples * phi_max from the optical axis.
uniform sampler2D inverse_lens;
uniform int inverse_samples;
uniform float phi_max;
uniform int size;                     // S

void main() {
    vec3 d = direction * to_map;  // the light at d in the map is at R d in the world
    // lighting.frag's direction() inverted: the wall at 2 phi from the nadir is seen along the ray at phi
    float phi = 0.5 * acos(clamp(-d.z, -1.0, 1.0));
    float x = phi / phi_max * float(inverse_samples);
    int k = clamp(int(x), 0, inverse_samples - 1);
    float r = mix(texelFetch(inverse_lens, ivec2(k, 0), 0).r, texelFetch(inverse_lens, ivec2(k + 1, 0), 0).r,
                  x - float(k));
    float along = length(d.xy);
    vec2 azimuth = along > 0.0 ? d.xy / along : vec2(1.0, 0.0);
    // the image's azimuth is the world's less the roll
    azimuth = vec2(roll.x * azimuth.x + roll.y * azimuth.y, roll.x * azimuth.y - roll.y * azimuth.x);
    vec2 pixel = vec2(fisheye.x + r * azimuth.x * fisheye.z, fisheye.y - r * azimuth.y * fisheye.z);  // col, row
    vec2 texel = floor(pixel) + 0.5;  // fragment (x, y) = texel (col, row), as the lighting pass's target
    gl_Position = phi <= phi_max ? vec4(texel / float(size) * 2.0 - 1.0, 0.0, 1.0) : vec4(2.0, 2.0, 0.0, 1.0);
    gl_PointSize = 3.0;
}
