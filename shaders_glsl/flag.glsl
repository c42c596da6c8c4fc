// The seed's flag r(u, v) = [u W, v H, D sin(K u + phase)] and its closed-form
// unit normal normalize([-K D cos(K u + phase), 0, W]) (vkpipe/surfaces.py,
// Flag). One definition for the vertex shaders, which evaluate an animated flag
// per vertex from its (u, v) alone, and for flag.comp, which writes the same
// points into a buffer so tests/test_evaluation.py can hold them against numpy.
// shape = (W, H, D, K).
void flag_point(vec2 uv, vec4 shape, float phase, out vec3 position, out vec3 normal) {
    float W = shape.x, H = shape.y, D = shape.z, K = shape.w;
    float angle = K * uv.x + phase;
    float slope = -K * D * cos(angle);
    position = vec3(uv.x * W, uv.y * H, D * sin(angle));
    normal = vec3(slope, 0.0, W) * inversesqrt(slope * slope + W * W);
}
