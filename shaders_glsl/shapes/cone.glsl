// The cone (vkpipe/shapes/cone.py): [R (1 − v) cos 2πu, R (1 − v) sin 2πu, (v − ½) height],
// shape = (R, height, 0, 0); u periodic, apex at v = 1. r_u × r_v =
// 2πR (1 − v) [h cos 2πu, h sin 2πu, R]: the normal in closed form, the same along each
// generator, so also the limit at the apex where r_u vanishes.
#ifndef SHAPES_CONE_GLSL
#define SHAPES_CONE_GLSL

void cone_geometry(vec2 uv, vec4 shape, out vec3 position, out vec3 r_u, out vec3 r_v, out vec3 normal) {
    float R = shape.x, height = shape.y;
    vec2 a = surface_turn(uv.x);
    float rho = R * (1.0 - uv.y);
    position = vec3(rho * a, (uv.y - 0.5) * height);
    r_u = (SURFACE_TWO_PI * rho) * vec3(-a.y, a.x, 0.0);
    r_v = vec3(-R * a, height);
    normal = vec3(height * a, R) * inversesqrt(height * height + R * R);
}

vec2 cone_uv(vec3 q, vec4 shape) {
    return vec2(surface_azimuth(q), q.z / shape.y + 0.5);
}

bool cone_wrap(inout vec2 uv) {
    uv.x = surface_wrap_unit(uv.x);
    return surface_unit_interval(uv.y);
}

#endif
