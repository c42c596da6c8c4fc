#version 450
#extension GL_GOOGLE_include_directive : require
// The flag (flag.glsl) evaluated into an interleaved vertex buffer (px py pz
// nx ny nz u v), in surfaces.tessellate's vertex order: vertex k = j (M + 1) + i
// at (u, v) = (i / M, j / N). The renderer's "compute" evaluation draws from
// it; its default, "vertex", evaluates flag.glsl in the vertex shader instead
// (faster on lavapipe: no dispatch, docs/performance.md).
#include "flag.glsl"
layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) writeonly buffer Vertices { vec4 vertices[]; };   // two per vertex
layout(std140, set = 0, binding = 1) uniform Flag {
    vec4 shape;    // W, H, D, K
    vec4 motion;   // x = phase
    uvec4 grid;    // M, N, vertex count
} flag;

void main() {
    uint k = gl_GlobalInvocationID.x;
    if (k >= flag.grid.z) return;
    uint columns = flag.grid.x + 1u;
    vec2 uv = vec2(float(k % columns) / float(flag.grid.x), float(k / columns) / float(flag.grid.y));
    vec3 position, normal;
    flag_point(uv, flag.shape, flag.motion.x, position, normal);
    vertices[2u * k] = vec4(position, normal.x);
    vertices[2u * k + 1u] = vec4(normal.yz, uv);
}
