// The exact parametric surfaces of the built-in shapes, evaluated per pixel by the
// deferred shading pass at the pixel's (u, v): the same r(u, v), derivatives and
// oriented unit normal as the shape's numpy definition (vkpipe/shapes/), in float32.
// Include after common.glsl. Which surface: the specialization constant SURFACE_KIND
// (a shape's `shading_kind`), its parameters: ObjectData.surface_shape and, for the
// flag, the phase ObjectData.params.z (a shape's `shading_values()`).
//
//   surface_geometry(uv, position, r_u, r_v, normal): model space; normal is unit and
//     points as the shape's Surface.normal (outward on closed surfaces), closed forms
//     where r_u × r_v vanishes (sphere poles, cone apex).
//   surface_on_ray(origin, direction, uv, world_position, world_normal): from uv, the
//     point where the world-space ray origin + t·direction (direction of unit length)
//     meets the surface (the sphere's exact hit, Newton steps on (u, v) for the others),
//     or false; see below.
//   surface_hit(origin, direction, world_point, uv, world_position, world_normal): the
//     same from a point near the surface on the ray (a pixel's rasterized point)
//     instead of a (u, v), by cheaper means where a shape has them.
//   surface_uv(position), surface_uv_at(world_position): the (u, v) of a point on the
//     surface in closed form.
//
// tests/test_surface_glsl.py runs them through surface_check.comp against numpy.
#ifndef SURFACES_GLSL
#define SURFACES_GLSL

#define SURFACE_NONE 0
#define SURFACE_SPHERE 1
#define SURFACE_TORUS 2
#define SURFACE_CYLINDER 3
#define SURFACE_CONE 4
#define SURFACE_PLANE 5
#define SURFACE_MOBIUS 6
#define SURFACE_FLAG 7

const float SURFACE_PI = 3.14159265358979;
const float SURFACE_TWO_PI = 6.28318530717959;

// cos and sin of 2πu, the angle reduced to [−π, π] first (exactly: u − round(u)).
vec2 surface_turn(float u) {
    float a = SURFACE_TWO_PI * (u - round(u));
    return vec2(cos(a), sin(a));
}

// cos and sin of πv for v in [0, 1], taken from the nearer pole: sin is exactly 0 at
// v = 0 and 1, and keeps its relative precision near both.
vec2 surface_half_turn(float v) {
    bool upper = v > 0.5;
    float b = SURFACE_PI * (upper ? 1.0 - v : v);
    return vec2(upper ? -cos(b) : cos(b), sin(b));
}

// A periodic parameter into [0, 1].
float surface_wrap_unit(float t) {
    return t - floor(t);
}

// u = atan(y, x) / 2π in [0, 1] of a point (0 on the z axis, where it has none).
float surface_azimuth(vec3 q) {
    return q.x != 0.0 || q.y != 0.0 ? surface_wrap_unit(atan(q.y, q.x) / SURFACE_TWO_PI) : 0.0;
}

// The root nearer 0 of a t² + 2 b t + c (cancellation-free; a may be 0); false when the
// roots are not real.
bool surface_small_root(float a, float b, float c, out float t) {
    float discriminant = b * b - a * c;
    float s = -(b + (b < 0.0 ? -1.0 : 1.0) * sqrt(max(discriminant, 0.0)));
    float t1 = s / a, t2 = c / s;
    t = abs(t1) < abs(t2) ? t1 : t2;
    return discriminant >= 0.0 && s != 0.0;
}

// The unit direction of a point's (x, y) from the z axis ((1, 0) on the axis).
vec2 surface_radial(vec3 q) {
    float rho = length(q.xy);
    return rho > 0.0 ? q.xy / rho : vec2(1.0, 0.0);
}

// A bounded parameter: false outside [0, 1] by more than float32 noise, else clamped into it.
#define SURFACE_DOMAIN_SLACK 1e-5
bool surface_unit_interval(inout float t) {
    bool inside = t >= -SURFACE_DOMAIN_SLACK && t <= 1.0 + SURFACE_DOMAIN_SLACK;
    t = clamp(t, 0.0, 1.0);
    return inside;
}

#include "shapes/sphere.glsl"
#include "shapes/torus.glsl"
#include "shapes/cylinder.glsl"
#include "shapes/cone.glsl"
#include "shapes/plane.glsl"
#include "shapes/mobius.glsl"
#include "shapes/flag.glsl"

void surface_geometry(vec2 uv, out vec3 position, out vec3 r_u, out vec3 r_v, out vec3 normal) {
    vec4 shape = object.surface_shape;
    if (SURFACE_KIND == SURFACE_SPHERE) {
        sphere_geometry(uv, shape, position, r_u, r_v, normal);
    } else if (SURFACE_KIND == SURFACE_TORUS) {
        torus_geometry(uv, shape, position, r_u, r_v, normal);
    } else if (SURFACE_KIND == SURFACE_CYLINDER) {
        cylinder_geometry(uv, shape, position, r_u, r_v, normal);
    } else if (SURFACE_KIND == SURFACE_CONE) {
        cone_geometry(uv, shape, position, r_u, r_v, normal);
    } else if (SURFACE_KIND == SURFACE_PLANE) {
        plane_geometry(uv, shape, position, r_u, r_v, normal);
    } else if (SURFACE_KIND == SURFACE_MOBIUS) {
        mobius_geometry(uv, shape, position, r_u, r_v, normal);
    } else if (SURFACE_KIND == SURFACE_FLAG) {
        flag_geometry(uv, shape, object.params.z, position, r_u, r_v, normal);
    } else {
        position = r_u = r_v = vec3(0.0);
        normal = vec3(0.0, 0.0, 1.0);
    }
}

// The (u, v) of a model-space point on the surface, in closed form (the inverse of r;
// Surface.reference_geometry's): a start for surface_on_ray from a point alone, e.g. a
// pixel's depth. Periodic u in [0, 1]; where u is free (the sphere's poles, the cone's
// apex, the axis) it is 0. A point off the surface gets the (u, v) of a point nearby.
vec2 surface_uv(vec3 position) {
    vec4 shape = object.surface_shape;
    if (SURFACE_KIND == SURFACE_SPHERE) return sphere_uv(position);
    if (SURFACE_KIND == SURFACE_TORUS) return torus_uv(position, shape);
    if (SURFACE_KIND == SURFACE_CYLINDER) return cylinder_uv(position, shape);
    if (SURFACE_KIND == SURFACE_CONE) return cone_uv(position, shape);
    if (SURFACE_KIND == SURFACE_PLANE) return plane_uv(position, shape);
    if (SURFACE_KIND == SURFACE_MOBIUS) return mobius_uv(position, shape);
    if (SURFACE_KIND == SURFACE_FLAG) return flag_uv(position, shape);
    return vec2(0.0);
}

// Periodic parameters into [0, 1] (the Möbius band's u with its half twist, the sphere's
// v over its poles); false when (u, v) lies outside the surface's parameter domain.
bool surface_wrap(inout vec2 uv) {
    if (SURFACE_KIND == SURFACE_SPHERE) return sphere_wrap(uv);
    if (SURFACE_KIND == SURFACE_TORUS) return torus_wrap(uv);
    if (SURFACE_KIND == SURFACE_CYLINDER) return cylinder_wrap(uv);
    if (SURFACE_KIND == SURFACE_CONE) return cone_wrap(uv);
    if (SURFACE_KIND == SURFACE_PLANE) return plane_wrap(uv);
    if (SURFACE_KIND == SURFACE_MOBIUS) return mobius_wrap(uv);
    if (SURFACE_KIND == SURFACE_FLAG) return flag_wrap(uv);
    return false;
}

// surface_on_ray: the point of the surface on the ray, from the start uv (the G-buffer's
// interpolated (u, v)), in model space (the ray mapped by the inverse of the model matrix).
//
// The sphere: the exact hit (closed form) nearer the start point; refused (false) when
// the ray misses or that hit is farther from the start point than the chord a u-step of
// SURFACE_RAY_MAX_STEP makes on the equator (shapes/sphere.glsl).
//
// The other shapes: Newton on (u, v); the step solves r_u du + r_v dv − d dt = −(r − o) by
// Cramer's rule, which leaves t out: du = −[q, r_v, d] / [r_u, r_v, d],
// dv = −[r_u, q, d] / [r_u, r_v, d], q = r − o. At most SURFACE_RAY_STEPS steps, fewer
// when a step comes out below SURFACE_RAY_CONVERGED in u and v (float32 rounding: the
// point reached is the answer, evaluated already). From a start 0.003 off in u and v
// two steps reach float32 rounding, from 0.01 three (tests/test_surface_glsl.py), and
// each costs an evaluation of the surface. A step is refused when it is not finite (the
// ray grazes the surface, or r_u × r_v vanishes at the cone's apex), moves u or v by more than
// SURFACE_RAY_MAX_STEP, or leaves the parameter domain, and so is the result when it ends
// farther from the ray than it started.
//
// Refused: uv is left as given, and world_position, world_normal are the surface's at the
// given uv. Otherwise uv is the refined point's (periodic parameters wrapped into [0, 1]).
// world_normal = normalize(mat3(normal_matrix) · normal).
#ifndef SURFACE_RAY_STEPS
#define SURFACE_RAY_STEPS 3
#endif
#ifndef SURFACE_RAY_CONVERGED
#define SURFACE_RAY_CONVERGED 1.2e-7
#endif
#ifndef SURFACE_RAY_MAX_STEP
#define SURFACE_RAY_MAX_STEP 0.125
#endif

// The inverse of the model's linear part. A pass whose normal_matrix is the inverse
// transpose may define this as transpose(mat3(object.normal_matrix)) (cheaper per pixel).
#ifndef SURFACE_INVERSE_MODEL
#define SURFACE_INVERSE_MODEL inverse(mat3(object.model))
#endif

// surface_uv of a world-space point (the model's inverse applied first).
vec2 surface_uv_at(vec3 world_position) {
    return surface_uv(SURFACE_INVERSE_MODEL * (world_position - object.model[3].xyz));
}

// Newton from uv along the model-space ray o + t d (|d| = 1); on false, position and
// normal are the surface's at the given uv, which is left as it is.
bool surface_newton(vec3 o, vec3 d, inout vec2 uv, out vec3 position, out vec3 normal) {
    vec3 r_u, r_v;
    surface_geometry(uv, position, r_u, r_v, normal);
    vec3 start_position = position, start_normal = normal;
    float start_miss = length(cross(position - o, d));
    vec2 at = uv;
    bool ok = true;
    for (int i = 0; i < SURFACE_RAY_STEPS; ++i) {
        vec3 q = position - o;
        vec3 rv_d = cross(r_v, d);
        vec2 step = -vec2(dot(q, rv_d), dot(r_u, cross(q, d))) / dot(r_u, rv_d);
        float size = max(abs(step.x), abs(step.y));
        if (!(size <= SURFACE_RAY_MAX_STEP)) { ok = false; break; }
        if (size <= SURFACE_RAY_CONVERGED) break;
        at += step;
        if (!surface_wrap(at)) { ok = false; break; }
        surface_geometry(at, position, r_u, r_v, normal);
    }
    // Ending no farther from the ray than it started (up to float32 rounding of q).
    ok = ok && length(cross(position - o, d)) <= max(start_miss, 1e-6 * length(position - o));
    if (ok) {
        uv = at;
    } else {
        position = start_position;
        normal = start_normal;
    }
    return ok;
}

// surface_hit(origin, direction, world_point, uv, world_position, world_normal): as
// surface_on_ray, from a point near the surface on the ray (the pixel's rasterized point,
// from a depth buffer) instead of a (u, v). The sphere, cylinder and cone: their exact hit
// nearer the point (a quadratic), no trigonometry ((u, v) by atan only when read); the
// plane: its exact hit; the flag: Newton
// on t alone (x, y are linear in t), SURFACE_FLAG_STEPS steps of one sine and cosine
// (one reaches float32 rounding from a 40 × 2 grid's point; 0: the flag at the point's
// (u, v), no refinement, ~1500 EPS off the ray there); the torus and the Möbius band:
// surface_uv of the point, then surface_on_ray's Newton. Refused (false): the surface at
// the point's (u, v) (the sphere: the point projected onto it).
#ifndef SURFACE_FLAG_STEPS
#define SURFACE_FLAG_STEPS 1
#endif

bool surface_hit(vec3 origin, vec3 direction, vec3 world_point, out vec2 uv, out vec3 world_position,
                 out vec3 world_normal) {
    mat3 inverse_linear = SURFACE_INVERSE_MODEL;
    vec3 translation = object.model[3].xyz;
    vec3 o = inverse_linear * (origin - translation);
    vec3 d = normalize(inverse_linear * direction);
    vec3 p = inverse_linear * (world_point - translation);
    vec4 shape = object.surface_shape;
    vec3 position, normal, r_u, r_v;
    bool ok;
    if (SURFACE_KIND == SURFACE_SPHERE) {
        ok = sphere_hit(o, d, p, shape, SURFACE_RAY_MAX_STEP, uv, position, normal);
    } else if (SURFACE_KIND == SURFACE_PLANE) {
        ok = plane_hit(o, d, p, shape, uv, position, normal);
    } else if (SURFACE_KIND == SURFACE_CYLINDER) {
        ok = cylinder_hit(d, p, shape, SURFACE_RAY_MAX_STEP, uv, position, normal);
    } else if (SURFACE_KIND == SURFACE_CONE) {
        ok = cone_hit(d, p, shape, SURFACE_RAY_MAX_STEP, uv, position, normal);
    } else if (SURFACE_KIND == SURFACE_FLAG) {
        ok = flag_hit(o, d, p, shape, object.params.z, SURFACE_FLAG_STEPS, SURFACE_RAY_MAX_STEP, uv,
                      position, r_u, r_v, normal);
    } else {
        uv = surface_uv(p);
        ok = surface_newton(o, d, uv, position, normal);
    }
    world_position = (object.model * vec4(position, 1.0)).xyz;
    world_normal = normalize(mat3(object.normal_matrix) * normal);
    return ok;
}

bool surface_on_ray(vec3 origin, vec3 direction, inout vec2 uv, out vec3 world_position,
                    out vec3 world_normal) {
    mat3 inverse_linear = SURFACE_INVERSE_MODEL;
    vec3 o = inverse_linear * (origin - object.model[3].xyz);
    vec3 d = normalize(inverse_linear * direction);
    vec3 position, normal;
    bool ok = SURFACE_KIND == SURFACE_SPHERE
        ? sphere_on_ray(o, d, object.surface_shape, SURFACE_RAY_MAX_STEP, uv, position, normal)
        : surface_newton(o, d, uv, position, normal);
    world_position = (object.model * vec4(position, 1.0)).xyz;
    world_normal = normalize(mat3(object.normal_matrix) * normal);
    return ok;
}

#endif
