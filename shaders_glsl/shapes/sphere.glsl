// The sphere (vkpipe/shapes/sphere.py): R [cos 2πu sin πv, sin 2πu sin πv, cos πv],
// shape = (R, 0, 0, 0). The outward normal is r / R in closed form (r_u × r_v points
// inward and vanishes at the poles v = 0, 1). Beyond the poles the parameters continue
// over them: (u, −v) is (u + ½, v), (u, 1 + v) is (u + ½, 1 − v).
#ifndef SHAPES_SPHERE_GLSL
#define SHAPES_SPHERE_GLSL

void sphere_geometry(vec2 uv, vec4 shape, out vec3 position, out vec3 r_u, out vec3 r_v, out vec3 normal) {
    float R = shape.x;
    vec2 a = surface_turn(uv.x);          // cos, sin 2πu
    vec2 b = surface_half_turn(uv.y);     // cos, sin πv: exactly (±1, 0) at the poles
    normal = vec3(a.x * b.y, a.y * b.y, b.x);
    position = R * normal;
    r_u = (SURFACE_TWO_PI * R) * vec3(-a.y * b.y, a.x * b.y, 0.0);
    r_v = (SURFACE_PI * R) * vec3(a.x * b.x, a.y * b.x, -b.y);
}

bool sphere_wrap(inout vec2 uv) {
    if (uv.y < 0.0) uv = vec2(uv.x + 0.5, -uv.y);
    else if (uv.y > 1.0) uv = vec2(uv.x + 0.5, 2.0 - uv.y);
    uv.x = surface_wrap_unit(uv.x);
    return uv.y >= 0.0 && uv.y <= 1.0;
}

#endif
