// The open cylinder (vkpipe/shapes/cylinder.py): [R cos 2πu, R sin 2πu, (v − ½) height],
// shape = (R, height, 0, 0); u periodic. Normal (cos 2πu, sin 2πu, 0).
#ifndef SHAPES_CYLINDER_GLSL
#define SHAPES_CYLINDER_GLSL

void cylinder_geometry(vec2 uv, vec4 shape, out vec3 position, out vec3 r_u, out vec3 r_v, out vec3 normal) {
    float R = shape.x, height = shape.y;
    vec2 a = surface_turn(uv.x);
    normal = vec3(a, 0.0);
    position = vec3(R * a, (uv.y - 0.5) * height);
    r_u = (SURFACE_TWO_PI * R) * vec3(-a.y, a.x, 0.0);
    r_v = vec3(0.0, 0.0, height);
}

vec2 cylinder_uv(vec3 q, vec4 shape) {
    return vec2(surface_azimuth(q), q.z / shape.y + 0.5);
}

bool cylinder_wrap(inout vec2 uv) {
    uv.x = surface_wrap_unit(uv.x);
    return surface_unit_interval(uv.y);
}

#endif
