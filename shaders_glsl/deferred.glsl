// The deferred shading pass (vkpipe/deferred.py): one full-screen triangle per deferred
// object, scissored to its screen rectangle and kept by the stencil test to the pixels
// whose nearest surface is the object's (the visibility pass wrote its reference there),
// shading each once at the exact surface point on the pixel's ray. The including
// shader defines SHADE(N, P, texture_rgb) as a colour of shade.glsl and includes this
// file after common.glsl.
//
// The pixel's ray runs from the eye through the point the visibility pass rasterized
// (the frame's depth); (u, v) come from that point by the shape's closed-form inverse
// (surfaces.glsl's surface_uv_at), refined by surface_on_ray — except where less does
// as well (measured against the exact reference, lavapipe pays for every
// transcendental a pixel): the untextured sphere takes the exact ray hit and needs no
// (u, v); the flag's normal depends on u alone and is taken at the rasterized point's
// (u, v), no Newton step. Two-sided lighting: the normal is turned to the eye.
#define DEFERRED_SHADING
#include "texture.glsl"
#include "position.glsl"
#include "surfaces.glsl"
#include "shade.glsl"


layout(location = 0) out vec4 out_color;

#ifdef MULTISAMPLED
// MSAA (spirv/multisampled_*): per-sample shading without the sampleRateShading feature.
// The pass draws the rectangle once per sample (the instance, deferred.vert); the
// invocation for sample s reads sample s's depth, follows the ray through that sample's
// position (the standard 4-sample locations) and writes only that sample
// (gl_SampleMask; the stencil test is per sample); the target resolves as forward's does.
layout(set = 2, binding = 0) uniform sampler2DMS frame_depth;
layout(location = 0) flat in int sample_index;
const vec2 SAMPLE_LOCATIONS[4] = vec2[](vec2(0.375, 0.125), vec2(0.875, 0.375), vec2(0.125, 0.625),
                                        vec2(0.625, 0.875));
float depth_texel() { return texelFetch(frame_depth, ivec2(gl_FragCoord.xy), sample_index).x; }
vec2 sample_position() { return floor(gl_FragCoord.xy) + SAMPLE_LOCATIONS[sample_index]; }
#else
// The frame's depth (a depth-only view; the image is the read-only depth/stencil attachment).
layout(set = 2, binding = 0) uniform sampler2D frame_depth;
float depth_texel() { return texelFetch(frame_depth, ivec2(gl_FragCoord.xy), 0).x; }
vec2 sample_position() { return gl_FragCoord.xy; }
#endif

// The sphere's hit nearer the rasterized point (world space), no (u, v); the rasterized
// point and its radial normal where the ray misses (a grazing silhouette pixel).
void sphere_hit(vec3 eye, vec3 direction, vec3 raster, out vec3 P, out vec3 N) {
    mat3 inverse_linear = SURFACE_INVERSE_MODEL;
    vec3 centre = object.model[3].xyz;
    vec3 o = inverse_linear * (eye - centre);
    vec3 d = normalize(inverse_linear * direction);
    vec3 q = inverse_linear * (raster - centre);
    float R = object.surface_shape.x;
    float b = dot(o, d);
    float h2 = R * R - (dot(o, o) - b * b);
    if (h2 >= 0.0) {
        float h = sqrt(h2);
        vec3 near = o + (-b - h) * d, far = o + (-b + h) * d;
        q = (-b - h > 0.0 && distance(near, q) <= distance(far, q)) ? near : far;
    }
    P = (object.model * vec4(q, 1.0)).xyz;
    N = normalize(mat3(object.normal_matrix) * q);
}

// The texture's footprint: the rays through the neighbouring pixel centres (+x, +y) meet
// the tangent plane at P; the offsets solved in the surface's world-space (r_u, r_v)
// (least squares) are uv's steps (ray differentials: exact at a smooth interior pixel,
// no neighbour of the same object needed).
vec2 uv_step(vec3 eye, vec3 P, vec3 N, vec3 r_u, vec3 r_v, vec2 offset, float depth) {
    vec3 d = window_world_position(vec3(sample_position() + offset, depth)) - eye;
    float facing = dot(d, N);
    if (!(abs(facing) > 1e-12)) return vec2(0.0);
    vec3 dP = eye + (dot(P - eye, N) / facing) * d - P;
    float uu = dot(r_u, r_u), uv = dot(r_u, r_v), vv = dot(r_v, r_v);
    float det = uu * vv - uv * uv;
    if (!(det > 0.0)) return vec2(0.0);
    vec2 b = vec2(dot(r_u, dP), dot(r_v, dP));
    return vec2(vv * b.x - uv * b.y, uu * b.y - uv * b.x) / det;
}

void main() {
    float depth = depth_texel();
    vec3 eye = eye_position();
    vec3 raster = window_world_position(vec3(sample_position(), depth));
    vec3 direction = normalize(raster - eye);
    bool textured = TEXTURE_MODE != TEXTURE_NONE;
    vec2 uv = vec2(0.0);
    vec3 P, N;
    if (SURFACE_KIND == SURFACE_SPHERE && !textured) {
        sphere_hit(eye, direction, raster, P, N);
    } else if (SURFACE_KIND == SURFACE_FLAG) {
        uv = clamp(surface_uv_at(raster), 0.0, 1.0);
        vec3 p, r_u, r_v, n;
        surface_geometry(uv, p, r_u, r_v, n);
        P = raster;
        N = normalize(mat3(object.normal_matrix) * n);
    } else {
        uv = surface_uv_at(raster);
        surface_on_ray(eye, direction, uv, P, N);
    }
    if (dot(N, direction) > 0.0) N = -N;
    vec3 texture_rgb = vec3(1.0);
    if (TEXTURE_MODE == TEXTURE_IMAGE) {
        vec3 p, r_u, r_v, n;
        surface_geometry(uv, p, r_u, r_v, n);
        mat3 linear = mat3(object.model);
        r_u = linear * r_u;
        r_v = linear * r_v;
        texture_rgb = texture_colour_at(uv, uv_step(eye, P, N, r_u, r_v, vec2(1.0, 0.0), depth),
                                        uv_step(eye, P, N, r_u, r_v, vec2(0.0, 1.0), depth));
    } else if (TEXTURE_MODE == TEXTURE_CHECKER) {
        texture_rgb = checker_colour(uv);
    }
    out_color = vec4(SHADE(N, P, texture_rgb), material_opacity());
#ifdef MULTISAMPLED
    gl_SampleMask[0] = 1 << sample_index;
#endif
}
