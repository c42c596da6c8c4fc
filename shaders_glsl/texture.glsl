// Texture lookup for fragment shaders: procedural checker or a sampled image.
// Only the textured variants (compiled with -DTEXTURED into spirv/textured/)
// interpolate texture coordinates: llvmpipe pays per varying per vertex and
// per triangle, so untextured pipelines do not carry them. UV_LOCATION is the
// first of the two input locations, set by the including shader.
#ifdef TEXTURED
layout(set = 1, binding = 0) uniform sampler2D material_texture;
layout(location = UV_LOCATION) in vec2 uv;
layout(location = UV_LOCATION + 1) noperspective in vec2 uv_affine;

// Checker colours (documented in docs/scene-format.md).
const vec3 CHECKER_EVEN = vec3(1.0);
const vec3 CHECKER_ODD = vec3(0.25);

vec3 texture_colour(vec2 uv_perspective, vec2 uv_affine) {
    if (TEXTURE_MODE == TEXTURE_NONE) return vec3(1.0);
    vec2 uv = AFFINE_TEXTURE ? uv_affine : uv_perspective;
    if (TEXTURE_MODE == TEXTURE_CHECKER) {
        vec2 squares = object.texture_params.yz;
        // Clamp so u = 1 (or v = 1) belongs to the last square, as in the reference.
        vec2 index = min(floor(uv * squares), squares - 1.0);
        return mod(index.x + index.y, 2.0) < 0.5 ? CHECKER_EVEN : CHECKER_ODD;
    }
    return texture(material_texture, uv).rgb;
}

vec3 surface_texture() { return texture_colour(uv, uv_affine); }
#else
vec3 surface_texture() { return vec3(1.0); }
#endif
