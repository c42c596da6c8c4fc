#version 450
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "vertex.glsl"

// The formula evaluated per vertex, for both sides (the fragment shader picks
// one with gl_FrontFacing: two-sided lighting). Ambient + diffuse is kept
// apart from specular so a texture can scale only the former.
layout(location = 0) out vec3 front_ambient_diffuse;
layout(location = 1) out vec3 front_specular;
layout(location = 2) out vec3 back_ambient_diffuse;
layout(location = 3) out vec3 back_specular;
#ifdef TEXTURED
layout(location = 4) out vec2 uv;
layout(location = 5) noperspective out vec2 uv_affine;
#endif

void main() {
    vec3 position, normal;
    object_vertex(position, normal);
    vec3 P = (object.model * vec4(position, 1.0)).xyz;
    vec3 N = normalize(mat3(object.normal_matrix) * normal);
    vec3 V = normalize(eye_position() - P);
    blinn_phong_split(N, P, V, front_ambient_diffuse, front_specular);
    blinn_phong_split(-N, P, V, back_ambient_diffuse, back_specular);
#ifdef TEXTURED
    uv = in_uv;
    uv_affine = in_uv;
#endif
    gl_Position = object.mvp * vec4(position, 1.0);
}
