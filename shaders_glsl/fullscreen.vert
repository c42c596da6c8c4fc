#version 450

// One triangle that covers the whole target, from the vertex index alone (no
// vertex buffer): (-1, -1), (3, -1), (-1, 3) in NDC, clipped to the screen.
// Compiled with -DMULTISAMPLED (spirv/multisampled/) for the deferred shading pass
// with MSAA: instance s shades sample s of every pixel (deferred.glsl).
#ifdef MULTISAMPLED
layout(location = 0) flat out int sample_index;
#endif

void main() {
    vec2 corner = vec2((gl_VertexIndex << 1) & 2, gl_VertexIndex & 2);
    gl_Position = vec4(corner * 2.0 - 1.0, 0.0, 1.0);
#ifdef MULTISAMPLED
    sample_index = gl_InstanceIndex;
#endif
}
