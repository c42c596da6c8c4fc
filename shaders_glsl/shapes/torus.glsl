// The torus (vkpipe/shapes/torus.py): [(R + r cos 2πv) cos 2πu, (R + r cos 2πv) sin 2πu,
// r sin 2πv], shape = (R, r, 0, 0); both parameters periodic. r_u × r_v =
// 4π² r ρ (cos 2πu cos 2πv, sin 2πu cos 2πv, sin 2πv), ρ = R + r cos 2πv: the normal in
// closed form, with the sign of ρ (a self-intersecting torus, R < r, turns it over where ρ < 0).
#ifndef SHAPES_TORUS_GLSL
#define SHAPES_TORUS_GLSL

void torus_geometry(vec2 uv, vec4 shape, out vec3 position, out vec3 r_u, out vec3 r_v, out vec3 normal) {
    float R = shape.x, r = shape.y;
    vec2 a = surface_turn(uv.x), b = surface_turn(uv.y);
    float rho = R + r * b.x;
    position = vec3(rho * a.x, rho * a.y, r * b.y);
    r_u = SURFACE_TWO_PI * vec3(-rho * a.y, rho * a.x, 0.0);
    r_v = (SURFACE_TWO_PI * r) * vec3(-b.y * a.x, -b.y * a.y, b.x);
    normal = (rho < 0.0 ? -1.0 : 1.0) * vec3(a.x * b.x, a.y * b.x, b.y);
}

// (u, v) of a point on the torus: its azimuth and its angle about the tube's centre
// circle there; or, on the part of a self-intersecting torus where ρ < 0 (past the axis),
// the opposite azimuth with ρ = −|q.xy|: the tube whose distance from the point is nearer r.
vec2 torus_uv(vec3 q, vec4 shape) {
    float R = shape.x, r = shape.y;
    float rho = length(q.xy);
    bool past_axis = abs(length(vec2(rho + R, q.z)) - r) < abs(length(vec2(rho - R, q.z)) - r);
    float u = surface_azimuth(q);
    return past_axis
        ? vec2(surface_wrap_unit(u + 0.5), surface_wrap_unit(atan(q.z, -rho - R) / SURFACE_TWO_PI))
        : vec2(u, surface_wrap_unit(atan(q.z, rho - R) / SURFACE_TWO_PI));
}

bool torus_wrap(inout vec2 uv) {
    uv = vec2(surface_wrap_unit(uv.x), surface_wrap_unit(uv.y));
    return true;
}

#endif
