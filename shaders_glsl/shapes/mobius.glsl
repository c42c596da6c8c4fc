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

// (u, v) of a point on the band (vkpipe/shapes/mobius.py's mobius_coords): its azimuth θ
// fixes πu up to the sign of R + s cos πu, so πu is θ/2 or θ/2 + π/2; for each, s is the
// point's offset from the centre circle along that ruling and the residual its distance
// off it. The candidate with the smaller residual wins; (πu + π, −s) is the same point.
vec2 mobius_uv(vec3 q, vec4 shape) {
    float R = shape.x, width = shape.y;
    float rho = length(q.xy);
    float half_theta = 0.5 * (q.x != 0.0 || q.y != 0.0 ? atan(q.y, q.x) : 0.0);
    float c = cos(half_theta), s = sin(half_theta);
    // πu = θ/2 (ruling (cos, sin)(θ/2), in the half plane of azimuth θ) ...
    float offset_a = (rho - R) * c + q.z * s, miss_a = abs(q.z * c - (rho - R) * s);
    // ... or θ/2 + π/2 (ruling (−sin, cos)(θ/2), in the half plane of azimuth θ + π).
    float offset_b = (rho + R) * s + q.z * c, miss_b = abs((rho + R) * c - q.z * s);
    bool b = miss_b < miss_a;
    float phi = b ? half_theta + 0.5 * SURFACE_PI : half_theta;
    float offset = b ? offset_b : offset_a;
    if (phi < 0.0) { phi += SURFACE_PI; offset = -offset; }
    if (phi >= SURFACE_PI) { phi -= SURFACE_PI; offset = -offset; }
    return vec2(phi / SURFACE_PI, offset / width + 0.5);
}

bool mobius_wrap(inout vec2 uv) {
    float turns = floor(uv.x);
    uv.x -= turns;
    if (mod(turns, 2.0) != 0.0) uv.y = 1.0 - uv.y;
    return surface_unit_interval(uv.y);
}

#endif
