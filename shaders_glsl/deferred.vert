#version 450
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

// The deferred shading pass's vertex stage (vkpipe/deferred.py): two triangles over
// the object's screen rectangle, (x0, y0, x1, y1) in NDC in the fourth column of
// ObjectData.normal_matrix (unused by the mat3 every shader reads; the plan writes it
// each frame, so the recorded commands stay the same as the object or camera moves).
// Compiled with -DMULTISAMPLED (spirv/multisampled_deferred.vert.spv): instance s shades sample s of
// every pixel (deferred.glsl).
#ifdef MULTISAMPLED
layout(location = 0) flat out int sample_index;
#endif

const int CORNERS[6] = int[](0, 1, 2, 2, 1, 3);

void main() {
    vec4 rect = object.normal_matrix[3];
    int corner = CORNERS[gl_VertexIndex];
    gl_Position = vec4((corner & 1) != 0 ? rect.z : rect.x, (corner & 2) != 0 ? rect.w : rect.y, 0.0, 1.0);
#ifdef MULTISAMPLED
    sample_index = gl_InstanceIndex;
#endif
}
