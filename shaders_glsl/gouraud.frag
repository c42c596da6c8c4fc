#version 450
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#define UV_LOCATION 4
#include "texture.glsl"
#include "output.glsl"

layout(location = 0) in vec3 front_ambient_diffuse;
layout(location = 1) in vec3 front_specular;
layout(location = 2) in vec3 back_ambient_diffuse;
layout(location = 3) in vec3 back_specular;

void main() {
    vec3 ambient_diffuse = gl_FrontFacing ? front_ambient_diffuse : back_ambient_diffuse;
    vec3 specular = gl_FrontFacing ? front_specular : back_specular;
    // Clamped after interpolation (the per-vertex sums may exceed 1).
    vec3 color = surface_texture() * ambient_diffuse + specular;
    write_fragment(clamp(color, 0.0, 1.0), material_opacity());
}
