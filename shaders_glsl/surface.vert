#version 450
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(location = 0) in vec3 in_position;
layout(location = 1) in vec3 in_normal;
layout(location = 2) in vec2 in_uv;

layout(location = 0) out vec3 world_position;
layout(location = 1) out vec3 world_normal;
#ifdef TEXTURED
layout(location = 2) out vec2 uv;
// The same coordinates interpolated linearly in screen space, to show the
// seed's warping failure when `interpolation = "affine"`.
layout(location = 3) noperspective out vec2 uv_affine;
#endif

void main() {
    world_position = (object.model * vec4(in_position, 1.0)).xyz;
    // Normals need the inverse transpose so non-uniform scaling keeps them perpendicular.
    world_normal = mat3(object.normal_matrix) * in_normal;
#ifdef TEXTURED
    uv = in_uv;
    uv_affine = in_uv;
#endif
    gl_Position = object.mvp * vec4(in_position, 1.0);
}
