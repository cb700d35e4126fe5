#version 430 core
// Linear relit radiance (exposure already applied) -> display code values in an 8-bit target.
// CURVE 0 linear: clip to [0, 1]; 1 srgb: the sRGB OETF (IEC 61966-2-1, processing/tonemap.srgb_encode);
// 2 filmic: Narkowicz's fit of the ACES reference tone curve, x (2.51 x + 0.03) / (x (2.43 x + 0.59) + 0.14),
// clipped to [0, 1], then the sRGB OETF (processing/tonemap.filmic_encode).
uniform sampler2D relit;
uniform ivec4 viewport;  // x, y, width, height of the target rectangle
uniform int curve;
out vec4 display;

vec3 srgb(vec3 x) {
    x = clamp(x, 0.0, 1.0);
    return mix(12.92 * x, 1.055 * pow(x, vec3(1.0 / 2.4)) - 0.055, step(vec3(0.0031308), x));
}

void main() {
    vec2 uv = (gl_FragCoord.xy - vec2(viewport.xy)) / vec2(viewport.zw);
    vec3 x = max(texture(relit, uv).rgb, 0.0);
    vec3 y;
    if (curve == 0) {
        y = clamp(x, 0.0, 1.0);
    } else if (curve == 1) {
        y = srgb(x);
    } else {
        y = srgb(clamp(x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0));
    }
    display = vec4(y, 1.0);
}
