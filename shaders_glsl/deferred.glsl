// The deferred shading pass (vkpipe/deferred.py): per deferred object its screen
// rectangle (deferred.vert), shading each pixel the G-buffer gives to
// this object once, at the exact surface point on the pixel's ray. The including
// shader defines SHADE(N, P, texture_rgb) as a colour of shade.glsl and includes this
// file after common.glsl.
#define DEFERRED_SHADING
#include "texture.glsl"
#include "position.glsl"
#include "surfaces.glsl"
#include "shade.glsl"
#include "gbuffer.glsl"

layout(location = 0) out vec4 out_color;

#ifdef MULTISAMPLED
// MSAA (spirv/multisampled_*): per-sample shading without the sampleRateShading feature.
// The pass draws the rectangle once per sample (the instance, deferred.vert); the
// invocation for sample s reads the G-buffer's sample s, follows the ray through that
// sample's position (the standard 4-sample locations) and writes only that sample
// (gl_SampleMask); the target resolves as forward's does.
layout(set = 2, binding = 0) uniform sampler2DMS gbuffer;
layout(location = 0) flat in int sample_index;
const vec2 SAMPLE_LOCATIONS[4] = vec2[](vec2(0.375, 0.125), vec2(0.875, 0.375), vec2(0.125, 0.625),
                                        vec2(0.625, 0.875));
vec4 gbuffer_texel() { return texelFetch(gbuffer, ivec2(gl_FragCoord.xy), sample_index); }
vec2 sample_position() { return floor(gl_FragCoord.xy) + SAMPLE_LOCATIONS[sample_index]; }
#else
layout(set = 2, binding = 0) uniform sampler2D gbuffer;
vec4 gbuffer_texel() { return texelFetch(gbuffer, ivec2(gl_FragCoord.xy), 0); }
vec2 sample_position() { return gl_FragCoord.xy; }
#endif

// The ray from the eye through a window position (any depth of it: the same ray).
vec3 pixel_ray(vec3 eye, vec2 window) {
    return normalize(window_world_position(vec3(window, 0.5)) - eye);
}

// How uv changes from this pixel to the next one right (.xy) and up (.zw), where the
// neighbouring pixels' rays meet the surface's tangent plane at P (normal N): the
// texture's mip level, from the surface's own derivatives r_u, r_v.
vec4 uv_gradients(vec3 eye, vec3 P, vec3 N, vec2 uv, vec2 window) {
    vec3 position, r_u, r_v, normal;
    surface_geometry(uv, position, r_u, r_v, normal);
    mat3 linear = mat3(object.model);
    r_u = linear * r_u;
    r_v = linear * r_v;
    // (du, dv) of a step dP within the tangent plane: the least-squares solution of
    // r_u du + r_v dv = dP (exact for dP in the plane of r_u and r_v).
    float uu = dot(r_u, r_u), uv_ = dot(r_u, r_v), vv = dot(r_v, r_v);
    float det = uu * vv - uv_ * uv_;
    float height = dot(P - eye, N);
    vec3 dx = pixel_ray(eye, window + vec2(1.0, 0.0));
    vec3 dy = pixel_ray(eye, window + vec2(0.0, 1.0));
    vec3 step_x = eye + dx * (height / dot(dx, N)) - P;
    vec3 step_y = eye + dy * (height / dot(dy, N)) - P;
    vec2 gx = vec2(vv * dot(r_u, step_x) - uv_ * dot(r_v, step_x), uu * dot(r_v, step_x) - uv_ * dot(r_u, step_x));
    vec2 gy = vec2(vv * dot(r_u, step_y) - uv_ * dot(r_v, step_y), uu * dot(r_v, step_y) - uv_ * dot(r_u, step_y));
    return vec4(gx, gy) / det;
}

void main() {
    uint word = packUnorm4x8(gbuffer_texel());
    if (gbuffer_tag(word) != deferred_tag()) discard;      // another object's pixel, or none
    vec3 eye = eye_position();
    vec2 start = gbuffer_uv(word), uv = start;
    vec2 window = sample_position();
    vec3 direction = pixel_ray(eye, window);
    vec3 P, N;
    bool front = gbuffer_front(word);
    // Near a silhouette the ray's two roots close in, and the refinement may reach the side
    // the rasterizer did not see (the normal then faces the other way): the start instead.
    if (surface_on_ray(eye, direction, uv, P, N) && (dot(N, direction) < 0.0) != front) {
        uv = start;
        vec3 position, r_u, r_v, normal;
        surface_geometry(uv, position, r_u, r_v, normal);
        P = (object.model * vec4(position, 1.0)).xyz;
        N = normalize(mat3(object.normal_matrix) * normal);
    }
    if (!front) N = -N;
    vec3 texture_rgb = vec3(1.0);
    if (TEXTURE_MODE == TEXTURE_IMAGE) {
        vec4 gradients = uv_gradients(eye, P, N, uv, window);
        texture_rgb = texture_colour_at(uv, gradients.xy, gradients.zw);
    } else if (TEXTURE_MODE == TEXTURE_CHECKER) {
        texture_rgb = checker_colour(uv);
    }
    out_color = vec4(SHADE(N, P, texture_rgb), material_opacity());
#ifdef MULTISAMPLED
    gl_SampleMask[0] = 1 << sample_index;
#endif
}
