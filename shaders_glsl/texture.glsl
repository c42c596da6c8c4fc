// Texture lookup for fragment shaders: procedural checker or a sampled image.
// Only the textured variants (compiled with -DTEXTURED into spirv/textured/)
// interpolate texture coordinates: llvmpipe pays per varying per vertex and
// per triangle, so untextured pipelines do not carry them. UV_LOCATION is the
// first of the two input locations, set by the including shader. The deferred
// shading pass (DEFERRED_SHADING defined) has no varyings: it looks the texture up
// at the exact surface's (u, v) with gradients from neighbouring pixels.
#if defined(TEXTURED) || defined(DEFERRED_SHADING)
layout(set = 1, binding = 0) uniform sampler2D material_texture;

// Checker colours (documented in docs/scene-format.md).
const vec3 CHECKER_EVEN = vec3(1.0);
const vec3 CHECKER_ODD = vec3(0.25);

vec3 checker_colour(vec2 uv) {
    vec2 squares = object.texture_params.yz;
    // Clamp so u = 1 (or v = 1) belongs to the last square, as in the reference.
    vec2 index = min(floor(uv * squares), squares - 1.0);
    return mod(index.x + index.y, 2.0) < 0.5 ? CHECKER_EVEN : CHECKER_ODD;
}
#endif

#ifdef TEXTURED
layout(location = UV_LOCATION) in vec2 uv;
layout(location = UV_LOCATION + 1) noperspective in vec2 uv_affine;

vec3 texture_colour(vec2 uv_perspective, vec2 uv_affine) {
    if (TEXTURE_MODE == TEXTURE_NONE) return vec3(1.0);
    vec2 uv = AFFINE_TEXTURE ? uv_affine : uv_perspective;
    if (TEXTURE_MODE == TEXTURE_CHECKER) return checker_colour(uv);
    return texture(material_texture, uv).rgb;
}

vec3 surface_texture() { return texture_colour(uv, uv_affine); }
#elif defined(DEFERRED_SHADING)
// The texture at uv, its mip level chosen from uv's change per pixel (duv_dx, duv_dy).
vec3 texture_colour_at(vec2 uv, vec2 duv_dx, vec2 duv_dy) {
    if (TEXTURE_MODE == TEXTURE_NONE) return vec3(1.0);
    if (TEXTURE_MODE == TEXTURE_CHECKER) return checker_colour(uv);
    return textureGrad(material_texture, uv, duv_dx, duv_dy).rgb;
}
#else
vec3 surface_texture() { return vec3(1.0); }
#endif
