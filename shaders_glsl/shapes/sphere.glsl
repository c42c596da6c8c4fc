// The sphere (vkpipe/shapes/sphere.py): R [cos 2πu sin πv, sin 2πu sin πv, cos πv],
// shape = (R, 0, 0, 0). The outward normal is r / R in closed form (r_u × r_v points
// inward and vanishes at the poles v = 0, 1). Beyond the poles the parameters continue
// over them: (u, −v) is (u + ½, v), (u, 1 + v) is (u + ½, 1 − v) (sphere_wrap; the
// shading pass's refinement is the exact hit, sphere_on_ray, no Newton step).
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

// The exact hit of the model-space ray o + t d (|d| = 1): the first one ahead (t > 0)
// within 2πR · max_step of the point at uv, as the exact reference shades the first hit
// (the second where the first is behind the eye or, clipped by the near plane, far from
// the point). False, uv left and position, normal the surface's there, when there is none.
// (u, v) of the hit by atan, the polar angle as atan(ρ, z) (acos would lose its precision
// near the poles).
bool sphere_on_ray(vec3 o, vec3 d, vec4 shape, float max_step, inout vec2 uv, out vec3 position,
                   out vec3 normal) {
    float R = shape.x;
    vec3 r_u, r_v;
    sphere_geometry(uv, shape, position, r_u, r_v, normal);
    vec3 closest = o - dot(o, d) * d;               // the ray's point nearest the centre
    float off_centre = length(closest);
    float half_chord2 = (R - off_centre) * (R + off_centre);
    if (!(half_chord2 >= 0.0)) return false;
    float half_chord = sqrt(half_chord2);
    float reach = SURFACE_TWO_PI * R * max_step;
    float ahead = -dot(o, d);                       // t of the closest point
    vec3 q = closest - half_chord * d;
    if (!(ahead > half_chord && distance(q, position) <= reach)) q = closest + half_chord * d;
    if (!(ahead + half_chord > 0.0 && distance(q, position) <= reach)) return false;
    float rho = length(q.xy);
    uv = vec2(rho > 0.0 ? surface_wrap_unit(atan(q.y, q.x) / SURFACE_TWO_PI) : uv.x,
              atan(rho, q.z) / SURFACE_PI);
    position = q;
    normal = normalize(q);
    return true;
}

// (u, v) of a point on (or near: radially projected) the sphere.
vec2 sphere_uv(vec3 q) {
    return vec2(surface_azimuth(q), atan(length(q.xy), q.z) / SURFACE_PI);
}

// The exact hit of the model-space ray o + t d (|d| = 1) nearer the point p (the
// rasterized point of the pixel): no trigonometry, (u, v) by atan only if read. False
// when the ray misses or that hit is farther than 2πR · max_step from p; then the point
// is p projected onto the sphere.
bool sphere_hit(vec3 o, vec3 d, vec3 p, vec4 shape, float max_step, out vec2 uv, out vec3 position,
                out vec3 normal) {
    float R = shape.x;
    vec3 closest = o - dot(o, d) * d;
    float off_centre = length(closest);
    float half_chord = sqrt(max((R - off_centre) * (R + off_centre), 0.0));
    vec3 q = closest + (dot(p - closest, d) < 0.0 ? -half_chord : half_chord) * d;
    bool ok = off_centre <= R && distance(q, p) <= SURFACE_TWO_PI * R * max_step;
    normal = normalize(ok ? q : p);
    position = R * normal;
    uv = sphere_uv(position);
    return ok;
}

bool sphere_wrap(inout vec2 uv) {
    if (uv.y < 0.0) uv = vec2(uv.x + 0.5, -uv.y);
    else if (uv.y > 1.0) uv = vec2(uv.x + 0.5, 2.0 - uv.y);
    uv.x = surface_wrap_unit(uv.x);
    return uv.y >= 0.0 && uv.y <= 1.0;
}

#endif
