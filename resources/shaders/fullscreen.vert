#version 430 core
// One triangle that covers the viewport: every pass over a grid of texels (Haar levels, the scan's pixels,
// tone mapping) draws this and works out its texel from gl_FragCoord.
void main() {
    vec2 corner = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(corner * 2.0 - 1.0, 0.0, 1.0);
}
