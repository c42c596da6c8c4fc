// The vertex inputs of the surface vertex shaders (one 32-byte interleaved
// layout, vkpipe/vk/pipeline.py), and where a vertex's position and normal
// come from: the buffer, or a surface evaluated from (u, v) (common.glsl's
// VERTEX_SOURCE; the animated flag: no per-frame tessellation or upload).
#include "flag.glsl"

layout(location = 0) in vec3 in_position;
layout(location = 1) in vec3 in_normal;
layout(location = 2) in vec2 in_uv;

void object_vertex(out vec3 position, out vec3 normal) {
    position = in_position;
    normal = in_normal;
    if (VERTEX_SOURCE == VERTEX_FROM_FLAG) flag_point(in_uv, object.surface_shape, object.params.z, position, normal);
}
