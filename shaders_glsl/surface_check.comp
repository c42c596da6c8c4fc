#version 450
#extension GL_GOOGLE_include_directive : require
// surfaces.glsl evaluated for a buffer of samples, so tests/test_surface_glsl.py can hold
// the GLSL against numpy's float64 surfaces: per sample, surface_geometry at its (u, v),
// surface_on_ray from that (u, v) along its world-space ray, and surface_uv_at of its
// point and surface_hit from it along the ray. The surface is the pipeline's
// SURFACE_KIND with ObjectData's surface_shape, phase and matrices (binding 1, as the
// shading passes read them); binding 2 holds the samples, read and written.
#include "common.glsl"
#include "surfaces.glsl"
layout(local_size_x = 64) in;

struct SurfaceSample {
    vec4 query;           // in: xy = (u, v)
    vec4 origin;          // in: xyz = the ray's world-space origin
    vec4 direction;       // in: xyz = its unit direction
    vec4 position;        // out: surface_geometry's (model space)
    vec4 r_u;
    vec4 r_v;
    vec4 normal;
    vec4 ray_uv;          // out: surface_on_ray's uv (xy), z = 1 where it returned true
    vec4 world_position;  // out: surface_on_ray's
    vec4 world_normal;
    vec4 point;           // in: xyz = a world-space point on the surface
    vec4 point_uv;        // out: surface_uv_at(point) (xy)
    vec4 hit_uv;          // out: surface_hit's along the ray from point: uv (xy), z = 1 where true
    vec4 hit_position;
    vec4 hit_normal;
};

layout(std430, set = 0, binding = 2) buffer Samples { SurfaceSample samples[]; };

void main() {
    uint k = gl_GlobalInvocationID.x;
    if (k >= uint(samples.length())) return;
    vec2 uv = samples[k].query.xy;
    vec3 position, r_u, r_v, normal;
    surface_geometry(uv, position, r_u, r_v, normal);
    samples[k].position = vec4(position, 0.0);
    samples[k].r_u = vec4(r_u, 0.0);
    samples[k].r_v = vec4(r_v, 0.0);
    samples[k].normal = vec4(normal, 0.0);
    vec3 world_position, world_normal;
    bool ok = surface_on_ray(samples[k].origin.xyz, samples[k].direction.xyz, uv, world_position, world_normal);
    samples[k].ray_uv = vec4(uv, ok ? 1.0 : 0.0, 0.0);
    samples[k].world_position = vec4(world_position, 0.0);
    samples[k].world_normal = vec4(world_normal, 0.0);
    samples[k].point_uv = vec4(surface_uv_at(samples[k].point.xyz), 0.0, 0.0);
    ok = surface_hit(samples[k].origin.xyz, samples[k].direction.xyz, samples[k].point.xyz, uv,
                     world_position, world_normal);
    samples[k].hit_uv = vec4(uv, ok ? 1.0 : 0.0, 0.0);
    samples[k].hit_position = vec4(world_position, 0.0);
    samples[k].hit_normal = vec4(world_normal, 0.0);
}
