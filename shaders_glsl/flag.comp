#version 450
// The seed's flag r(u, v) = [u W, v H, D sin(K u + phase)] and its closed-form
// unit normal normalize([-K D cos(K u + phase), 0, W]), evaluated on the device
// straight into the interleaved vertex buffer (px py pz nx ny nz u v), in the
// same vertex order as surfaces.tessellate: vertex k = j (M + 1) + i at
// (u, v) = (i / M, j / N). An animated flag then costs a dispatch per frame
// instead of a numpy evaluation and an upload (docs/performance.md).
layout(local_size_x = 256) in;

layout(std430, set = 0, binding = 0) writeonly buffer Vertices { vec4 vertices[]; };   // two per vertex
layout(std140, set = 0, binding = 1) uniform Flag {
    vec4 shape;    // W, H, D, K
    vec4 motion;   // x = phase
    uvec4 grid;    // M, N, vertex count
} flag;

void main() {
    uint k = gl_GlobalInvocationID.x;
    if (k >= flag.grid.z) return;
    uint columns = flag.grid.x + 1u;
    float u = float(k % columns) / float(flag.grid.x);
    float v = float(k / columns) / float(flag.grid.y);
    float W = flag.shape.x, H = flag.shape.y, D = flag.shape.z, K = flag.shape.w;
    float angle = K * u + flag.motion.x;
    float slope = -K * D * cos(angle);
    vec3 normal = vec3(slope, 0.0, W) * inversesqrt(slope * slope + W * W);
    vertices[2u * k] = vec4(u * W, v * H, D * sin(angle), normal.x);
    vertices[2u * k + 1u] = vec4(normal.yz, u, v);
}
