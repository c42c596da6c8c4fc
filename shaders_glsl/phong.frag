#version 450
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(location = 0) in vec3 world_position;
layout(location = 1) in vec3 world_normal;
layout(location = 2) in vec2 uv;

layout(location = 0) out vec4 out_color;

void main() {
    // Re-normalize: interpolation shortens the normal.
    vec3 N = normalize(world_normal);
    // Two-sided lighting: a visible back face is lit with the flipped normal.
    if (!gl_FrontFacing) N = -N;
    vec3 V = normalize(frame.eye.xyz - world_position);
    float shininess = object.params.x;
    vec3 color = vec3(0.0);
    for (int i = 0; i < frame.counts.x; ++i) {
        Light light = frame.lights[i];
        vec3 L = light.position.w > 0.5 ? normalize(light.position.xyz - world_position)
                                        : normalize(light.position.xyz);
        vec3 H = normalize(L + V);
        float diffuse = max(dot(N, L), 0.0);
        float cos_delta = max(dot(N, H), 0.0);
        // pow(0, 0) is undefined in GLSL; the formula's x^0 is 1.
        float specular = shininess > 0.0 ? pow(cos_delta, shininess) : 1.0;
        color += object.ka.rgb * light.La.rgb
               + (object.kd.rgb * diffuse + object.ks.rgb * specular) * light.Le.rgb;
    }
    out_color = vec4(clamp(color, 0.0, 1.0), object.params.y);
}
