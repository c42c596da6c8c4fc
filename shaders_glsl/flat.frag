#version 450
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#define UV_LOCATION 2
#include "texture.glsl"
#include "output.glsl"

layout(location = 0) in vec3 world_position;
layout(location = 1) in vec3 world_normal;

void main() {
    // The triangle's own normal: its world-space tangents are the screen-space
    // derivatives of the (planar) world position.
    vec3 N = normalize(cross(dFdx(world_position), dFdy(world_position)));
    vec3 V = normalize(eye_position() - world_position);
    // A visible face, front or back, is lit from the side the eye sees: the
    // flipped normal for back faces (two-sided lighting).
    if (dot(N, V) < 0.0) N = -N;
    vec3 texture_rgb = surface_texture();
    vec3 color = blinn_phong(N, world_position, V, material_kd() * texture_rgb, material_ka() * texture_rgb);
    write_fragment(clamp(color, 0.0, 1.0), material_opacity());
}
