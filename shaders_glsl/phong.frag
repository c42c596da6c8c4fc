#version 450
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#define UV_LOCATION 2
#include "texture.glsl"
#include "output.glsl"
#include "position.glsl"

layout(location = 1) in vec3 world_normal;

void main() {
    vec3 world_position = fragment_world_position();
    // Re-normalize: interpolation shortens the normal.
    vec3 N = normalize(world_normal);
    // Two-sided lighting: a visible back face is lit with the flipped normal.
    if (!gl_FrontFacing) N = -N;
    vec3 V = normalize(eye_position() - world_position);
    vec3 texture_rgb = surface_texture();
    vec3 color = blinn_phong(N, world_position, V, material_kd() * texture_rgb, material_ka() * texture_rgb);
    write_fragment(clamp(color, 0.0, 1.0), material_opacity());
}
