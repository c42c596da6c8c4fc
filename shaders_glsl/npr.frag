#version 450
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#define UV_LOCATION 2
#include "texture.glsl"
#include "output.glsl"
#include "position.glsl"

layout(location = 1) in vec3 world_normal;

// The seed's toon shader: two tones from the first light, black silhouettes.
void main() {
    vec3 world_position = fragment_world_position();
    vec3 N = normalize(world_normal);
    if (!gl_FrontFacing) N = -N;
    vec3 V = normalize(eye_position() - world_position);
    vec3 L = light_direction(0, world_position);
    float tone = dot(N, L) > 0.5 ? 1.0 : 0.5;
    vec3 kd = material_kd() * surface_texture();
    vec3 color = abs(dot(N, V)) < 0.2 ? vec3(0.0) : tone * kd;
    write_fragment(clamp(color, 0.0, 1.0), material_opacity());
}
