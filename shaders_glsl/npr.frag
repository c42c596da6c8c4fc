#version 450
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#define UV_LOCATION 2
#include "texture.glsl"
#include "output.glsl"
#include "position.glsl"
#include "shade.glsl"

layout(location = 1) in vec3 world_normal;

void main() {
    vec3 N = normalize(world_normal);
    if (!gl_FrontFacing) N = -N;
    write_fragment(npr_colour(N, fragment_world_position(), surface_texture()), material_opacity());
}
