// The deferred path's G-buffer word (vkpipe/vk/gbuffer.py), written by gbuffer.frag and
// read by deferred.glsl: 32 bits a pixel, stored as the four bytes of an RGBA8 texel
// (unpackUnorm4x8 / packUnorm4x8 are exact both ways), the format llvmpipe writes and
// fetches fastest: wider or integer formats cost the shading pass about what the
// shading does, and the visibility pass about what forward shading does.
//   bit 31       1 on a back face
//   bits 24..30  the tag: the object's place among the frame's deferred objects + 1
//                (ObjectData.texture_params.w; 0: no deferred object)
//   bits 12..23  u, bits 0..11 v: the interpolated (u, v) in [0, 1] to 1/4095, the
//                start of the exact surface's refinement along the pixel's ray
#define GBUFFER_UV_STEPS 4095.0

int deferred_tag() { return int(object.texture_params.w); }

uint gbuffer_word(int tag, bool front, vec2 uv) {
    uvec2 q = uvec2(round(clamp(uv, 0.0, 1.0) * GBUFFER_UV_STEPS));
    return (front ? 0u : 0x80000000u) | (uint(tag) << 24) | (q.x << 12) | q.y;
}

int gbuffer_tag(uint word) { return int((word >> 24) & 0x7fu); }
bool gbuffer_front(uint word) { return (word & 0x80000000u) == 0u; }
vec2 gbuffer_uv(uint word) { return vec2(uvec2((word >> 12) & 0xfffu, word & 0xfffu)) / GBUFFER_UV_STEPS; }
