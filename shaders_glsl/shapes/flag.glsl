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

// The hit of the model-space ray o + t d from t at p (the rasterized point): x and y are
// linear along the ray and in (u, v), so Newton is on t alone, for
// g(t) = z(t) − D sin(K x(t) / W + phase), one sine and cosine a step; at most `steps`
// steps (0: the flag at p's (u, v)), each refused when it moves t by more than
// W · max_step or is not finite. Position and normal are flag_point's at the hit's
// (u, v) = (x / W, y / H); false, and those of p's (u, v), when a step is refused or the
// hit lies off the flag.
bool flag_hit(vec3 o, vec3 d, vec3 p, vec4 shape, float phase, int steps, float max_step, out vec2 uv,
              out vec3 position, out vec3 r_u, out vec3 r_v, out vec3 normal) {
    float W = shape.x, D = shape.z, k = shape.w / shape.x;
    float t = dot(p - o, d);
    bool ok = true;
    for (int i = 0; i < steps; ++i) {
        float angle = k * (o.x + t * d.x) + phase;
        float step = -(o.z + t * d.z - D * sin(angle)) / (d.z - D * k * d.x * cos(angle));
        if (!(abs(step) <= W * max_step)) { ok = false; break; }
        t += step;
    }
    vec3 q = ok ? o + t * d : p;
    uv = flag_uv(q, shape);
    ok = flag_wrap(uv) && ok;
    if (!ok) uv = clamp(flag_uv(p, shape), 0.0, 1.0);
    flag_geometry(uv, shape, phase, position, r_u, r_v, normal);
    return ok;
}


#endif
