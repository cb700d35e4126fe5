#version 430 core
// A texel near a compact source (source_mark.vert): marked for the lighting pass's fine integral.
out vec4 mark;

void main() {
    mark = vec4(1.0);
}
