// The deferred shading pass (vkpipe/deferred.py): one full-screen triangle per deferred
// object, scissored to its screen rectangle, shading each pixel the G-buffer gives to
// this object once, at the exact surface point on the pixel's ray. The including
// shader defines SHADE(N, P, texture_rgb) as a colour of shade.glsl and includes this
// file after common.glsl.
#define DEFERRED_SHADING
#include "texture.glsl"
#include "position.glsl"
#include "surfaces.glsl"
#include "shade.glsl"

// (u, v, tag, window depth) per pixel (gbuffer.frag); tag = ±(object index + 1), 0: empty.
layout(set = 2, binding = 0) uniform sampler2D gbuffer;

layout(location = 0) out vec4 out_color;

// uv's change toward the neighbour at pixel + offset, or from the one at pixel − offset,
// of the same object (0 where neither is): one texel's step of the texture lookup.
// A jump of more than half the domain is a periodic seam, wrapped.
vec2 uv_step(ivec2 pixel, ivec2 offset, vec2 uv, float tag) {
    ivec2 last = textureSize(gbuffer, 0) - 1;
    vec4 ahead = texelFetch(gbuffer, clamp(pixel + offset, ivec2(0), last), 0);
    vec4 behind = texelFetch(gbuffer, clamp(pixel - offset, ivec2(0), last), 0);
    vec2 step = abs(ahead.z) == tag ? ahead.xy - uv : abs(behind.z) == tag ? uv - behind.xy : vec2(0.0);
    return step - round(step);
}

void main() {
    ivec2 pixel = ivec2(gl_FragCoord.xy);
    vec4 texel = texelFetch(gbuffer, pixel, 0);
    float tag = object.texture_params.x + 1.0;
    if (abs(texel.z) != tag) discard;
    // The pixel's ray, through the point the visibility pass rasterized.
    vec3 eye = eye_position();
    vec3 direction = normalize(window_world_position(vec3(gl_FragCoord.xy, texel.w)) - eye);
    vec2 uv = texel.xy;
    vec3 P, N;
    surface_on_ray(eye, direction, uv, P, N);
    if (texel.z < 0.0) N = -N;
    vec3 texture_rgb = vec3(1.0);
    if (TEXTURE_MODE == TEXTURE_IMAGE) {
        texture_rgb = texture_colour_at(uv, uv_step(pixel, ivec2(1, 0), texel.xy, tag),
                                        uv_step(pixel, ivec2(0, 1), texel.xy, tag));
    } else if (TEXTURE_MODE == TEXTURE_CHECKER) {
        texture_rgb = checker_colour(uv);
    }
    out_color = vec4(SHADE(N, P, texture_rgb), material_opacity());
}
