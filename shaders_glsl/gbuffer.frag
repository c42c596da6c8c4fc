#version 450
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "gbuffer.glsl"

// The deferred path's visibility pass (vkpipe/deferred.py), drawn with
// textured/surface.vert (for its uv) into the frame's depth and the G-buffer: one
// 32-bit word a pixel holding the deferred object's tag, the side it shows
// (gl_FrontFacing: two-sided lighting follows forward's rule) and its interpolated
// (u, v) (gbuffer.glsl). A pixel no deferred object covers keeps the clear, tag 0.
layout(location = 2) in vec2 uv;

layout(location = 0) out vec4 out_gbuffer;

void main() {
    out_gbuffer = unpackUnorm4x8(gbuffer_word(deferred_tag(), gl_FrontFacing, uv));
}
