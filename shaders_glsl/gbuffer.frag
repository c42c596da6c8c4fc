#version 450
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

// The deferred path's visibility pass (vkpipe/deferred.py), drawn with
// textured/surface.vert (for its uv) into the frame's depth and one RGBA32F
// G-buffer: the interpolated (u, v), the object's tag (its index in the scene + 1,
// negative on a back face: two-sided lighting follows gl_FrontFacing as in
// phong.frag) and the window depth. A pixel no object covers keeps the clear, tag 0.
layout(location = 2) in vec2 uv;

layout(location = 0) out vec4 out_gbuffer;

void main() {
    float tag = object.texture_params.x + 1.0;
    out_gbuffer = vec4(uv, gl_FrontFacing ? tag : -tag, gl_FragCoord.z);
}
