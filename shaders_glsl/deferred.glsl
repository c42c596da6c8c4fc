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
#include "gbuffer.glsl"

layout(set = 2, binding = 0) uniform sampler2D gbuffer;

layout(location = 0) out vec4 out_color;

// The ray from the eye through a window position (any depth of it: the same ray).
vec3 pixel_ray(vec3 eye, vec2 window) {
    return normalize(window_world_position(vec3(window, 0.5)) - eye);
}

// How uv changes from this pixel to the next one right (.xy) and up (.zw), where the
// neighbouring pixels' rays meet the surface's tangent plane at P (normal N): the
// texture's mip level, from the surface's own derivatives r_u, r_v.
vec4 uv_gradients(vec3 eye, vec3 P, vec3 N, vec2 uv) {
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
    vec3 dx = pixel_ray(eye, gl_FragCoord.xy + vec2(1.0, 0.0));
    vec3 dy = pixel_ray(eye, gl_FragCoord.xy + vec2(0.0, 1.0));
    vec3 step_x = eye + dx * (height / dot(dx, N)) - P;
    vec3 step_y = eye + dy * (height / dot(dy, N)) - P;
    vec2 gx = vec2(vv * dot(r_u, step_x) - uv_ * dot(r_v, step_x), uu * dot(r_v, step_x) - uv_ * dot(r_u, step_x));
    vec2 gy = vec2(vv * dot(r_u, step_y) - uv_ * dot(r_v, step_y), uu * dot(r_v, step_y) - uv_ * dot(r_u, step_y));
    return vec4(gx, gy) / det;
}

void main() {
    uint word = packUnorm4x8(texelFetch(gbuffer, ivec2(gl_FragCoord.xy), 0));
    if (gbuffer_tag(word) != deferred_tag()) discard;      // another object's pixel, or none
    vec3 eye = eye_position();
    vec2 start = gbuffer_uv(word), uv = start;
    vec3 direction = pixel_ray(eye, gl_FragCoord.xy);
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
        vec4 gradients = uv_gradients(eye, P, N, uv);
        texture_rgb = texture_colour_at(uv, gradients.xy, gradients.zw);
    } else if (TEXTURE_MODE == TEXTURE_CHECKER) {
        texture_rgb = checker_colour(uv);
    }
    out_color = vec4(SHADE(N, P, texture_rgb), material_opacity());
}
