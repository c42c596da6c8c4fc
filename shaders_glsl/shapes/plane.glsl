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

#endif
