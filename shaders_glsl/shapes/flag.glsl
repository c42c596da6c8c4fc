// The flag (vkpipe/shapes/flag.py): [u W, v H, D sin(K u + phase)], shape = (W, H, D, K),
// the phase ObjectData.params.z. Position and normal are flag.glsl's flag_point, the one
// definition the vertex shaders evaluate too; r_u = [W, 0, K D cos(K u + phase)], r_v = [0, H, 0].
#ifndef SHAPES_FLAG_GLSL
#define SHAPES_FLAG_GLSL
#include "../flag.glsl"

void flag_geometry(vec2 uv, vec4 shape, float phase, out vec3 position, out vec3 r_u, out vec3 r_v,
                   out vec3 normal) {
    flag_point(uv, shape, phase, position, normal);
    r_u = vec3(shape.x, 0.0, shape.w * shape.z * cos(shape.w * uv.x + phase));
    r_v = vec3(0.0, shape.y, 0.0);
}

vec2 flag_uv(vec3 q, vec4 shape) {
    return vec2(q.x / shape.x, q.y / shape.y);
}

bool flag_wrap(inout vec2 uv) {
    return surface_unit_interval(uv.x) && surface_unit_interval(uv.y);
}

#endif
