// The Möbius band (vkpipe/shapes/mobius.py): [(R + s cos πu) cos 2πu,
// (R + s cos πu) sin 2πu, s sin πu], s = (v − ½) width, shape = (R, width, 0, 0).
// r(u + 1, v) = r(u, 1 − v): u wraps with the half twist. Normal normalize(r_u × r_v)
// (orientation +1; it turns over across the seam u = 0 ≡ 1, as the band is not orientable).
#ifndef SHAPES_MOBIUS_GLSL
#define SHAPES_MOBIUS_GLSL

void mobius_geometry(vec2 uv, vec4 shape, out vec3 position, out vec3 r_u, out vec3 r_v, out vec3 normal) {
    float R = shape.x, width = shape.y;
    vec2 a = surface_turn(uv.x);          // cos, sin 2πu
    vec2 c = surface_half_turn(uv.x);     // cos, sin πu
    float s = (uv.y - 0.5) * width;
    float rho = R + s * c.x;
    float rho_u = -SURFACE_PI * s * c.y, rho_v = width * c.x;
    position = vec3(rho * a, s * c.y);
    r_u = vec3(rho_u * a.x - SURFACE_TWO_PI * rho * a.y, rho_u * a.y + SURFACE_TWO_PI * rho * a.x,
               SURFACE_PI * s * c.x);
    r_v = vec3(rho_v * a, width * c.y);
    normal = normalize(cross(r_u, r_v));
}

bool mobius_wrap(inout vec2 uv) {
    float turns = floor(uv.x);
    uv.x -= turns;
    if (mod(turns, 2.0) != 0.0) uv.y = 1.0 - uv.y;
    return surface_unit_interval(uv.y);
}

#endif
