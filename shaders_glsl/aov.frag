#version 450
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

// The AOV pass (vkpipe/aov_pass.py): what the nearest surface is at each pixel
// centre, drawn after the colour passes with textured/surface.vert (for its
// uv), depth-tested and one sample per pixel whatever the image's MSAA.
// Attachment 0: view distance, object index, u, v. Attachment 1: the world
// normal of the side facing the camera, and 1 where a surface was drawn. An
// empty pixel keeps the clear values (aov_pass.CLEAR_VALUES): +inf, -1, 0, 0.
layout(location = 1) in vec3 world_normal;
layout(location = 2) in vec2 uv;

layout(location = 0) out vec4 out_depth_id_uv;
layout(location = 1) out vec4 out_normal_coverage;

void main() {
    // Perspective projection: w_clip = -z_view, the distance along the view axis,
    // and gl_FragCoord.w = 1 / w_clip (interpolated exactly across the triangle).
    float distance = 1.0 / gl_FragCoord.w;
    vec3 N = normalize(world_normal);
    // The side the camera sees, by the rule the shading uses (phong.frag).
    if (!gl_FrontFacing) N = -N;
    out_depth_id_uv = vec4(distance, object.texture_params.x, uv);
    out_normal_coverage = vec4(N, 1.0);
}
