#version 450
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "vertex.glsl"


layout(location = 0) out vec3 world_position;
layout(location = 1) out vec3 world_normal;
#ifdef TEXTURED
layout(location = 2) out vec2 uv;
// The same coordinates interpolated linearly in screen space, to show the
// seed's warping failure when `interpolation = "affine"`.
layout(location = 3) noperspective out vec2 uv_affine;
#endif

void main() {
    vec3 position, normal;
    object_vertex(position, normal);
    world_position = (object.model * vec4(position, 1.0)).xyz;
    // Normals need the inverse transpose so non-uniform scaling keeps them perpendicular.
    world_normal = mat3(object.normal_matrix) * normal;
#ifdef TEXTURED
    uv = in_uv;
    uv_affine = in_uv;
#endif
    gl_Position = object.mvp * vec4(position, 1.0);
}
