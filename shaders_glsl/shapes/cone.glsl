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

// The exact hit of the model-space ray through p (the rasterized point) along d nearer p:
// the quadric x² + y² = (R/2 − k z)², k = R/h (vkpipe/shapes/cone.py's), on p + t d, its
// small root; z within ±h/2 keeps the cone's own nappe. No trigonometry ((u, v) by atan
// only if read). False when the ray misses, the hit leaves the height, or lies farther
// from p than 2πR · max_step; then p's (u, v).
bool cone_hit(vec3 d, vec3 p, vec4 shape, float max_step, out vec2 uv, out vec3 position, out vec3 normal) {
    float R = shape.x, height = shape.y, k = R / height;
    float rho = length(p.xy), along = 0.5 * R - k * p.z, t;
    bool ok = surface_small_root(dot(d.xy, d.xy) - k * k * d.z * d.z, dot(p.xy, d.xy) + along * k * d.z,
                                 (rho - along) * (rho + along), t);
    vec3 q = p + t * d;
    float v = q.z / height + 0.5;
    ok = ok && surface_unit_interval(v) && distance(q, p) <= SURFACE_TWO_PI * R * max_step;
    vec3 at = ok ? q : p;
    if (!ok) v = clamp(p.z / height + 0.5, 0.0, 1.0);
    vec2 radial = surface_radial(at);
    normal = vec3(height * radial, R) * inversesqrt(height * height + R * R);
    position = vec3(R * (1.0 - v) * radial, (v - 0.5) * height);
    uv = vec2(surface_azimuth(at), v);
    return ok;
}

bool cone_wrap(inout vec2 uv) {
    uv.x = surface_wrap_unit(uv.x);
    return surface_unit_interval(uv.y);
}

#endif
