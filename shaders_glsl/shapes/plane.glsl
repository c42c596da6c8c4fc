// The plane (vkpipe/shapes/plane.py): [(u − ½) width, 0, (½ − v) height], shape =
// (width, height, 0, 0); normal +y.
#ifndef SHAPES_PLANE_GLSL
#define SHAPES_PLANE_GLSL

void plane_geometry(vec2 uv, vec4 shape, out vec3 position, out vec3 r_u, out vec3 r_v, out vec3 normal) {
    float width = shape.x, height = shape.y;
    position = vec3((uv.x - 0.5) * width, 0.0, (0.5 - uv.y) * height);
    r_u = vec3(width, 0.0, 0.0);
    r_v = vec3(0.0, 0.0, -height);
    normal = vec3(0.0, 1.0, 0.0);
}

vec2 plane_uv(vec3 q, vec4 shape) {
    return vec2(q.x / shape.x + 0.5, 0.5 - q.z / shape.y);
}

bool plane_wrap(inout vec2 uv) {
    return surface_unit_interval(uv.x) && surface_unit_interval(uv.y);
}

// The exact hit of the model-space ray o + t d with the plane y = 0; false, and p (the
// rasterized point) dropped onto the plane, when the ray is parallel to it or the hit
// lies off the rectangle.
bool plane_hit(vec3 o, vec3 d, vec3 p, vec4 shape, out vec2 uv, out vec3 position, out vec3 normal) {
    uv = plane_uv(o - (o.y / d.y) * d, shape);
    bool ok = plane_wrap(uv);
    if (!ok) uv = clamp(plane_uv(p, shape), 0.0, 1.0);
    vec3 r_u, r_v;
    plane_geometry(uv, shape, position, r_u, r_v, normal);
    return ok;
}

#endif
