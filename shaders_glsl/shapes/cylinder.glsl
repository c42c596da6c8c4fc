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

// The exact hit of the model-space ray through p (the rasterized point, near the
// surface) along d nearer p: x² + y² = R² on p + t d, a quadratic in t whose small root
// has no cancellation. No trigonometry ((u, v) by atan only if read). False when the ray
// misses, runs along the axis, leaves the height, or that hit is farther from p than
// 2πR · max_step; then p projected onto the cylinder.
bool cylinder_hit(vec3 d, vec3 p, vec4 shape, float max_step, out vec2 uv, out vec3 position, out vec3 normal) {
    float R = shape.x, height = shape.y;
    float rho = length(p.xy), t;
    bool ok = surface_small_root(dot(d.xy, d.xy), dot(p.xy, d.xy), (rho - R) * (rho + R), t);
    vec3 q = p + t * d;
    float v = q.z / height + 0.5;
    ok = ok && surface_unit_interval(v) && distance(q, p) <= SURFACE_TWO_PI * R * max_step;
    vec3 at = ok ? q : p;
    if (!ok) v = clamp(p.z / height + 0.5, 0.0, 1.0);
    vec2 radial = surface_radial(at);
    normal = vec3(radial, 0.0);
    position = vec3(R * radial, (v - 0.5) * height);
    uv = vec2(surface_azimuth(at), v);
    return ok;
}

bool cylinder_wrap(inout vec2 uv) {
    uv.x = surface_wrap_unit(uv.x);
    return surface_unit_interval(uv.y);
}

#endif
