// Texture lookup for fragment shaders: procedural checker or a sampled image.
layout(set = 1, binding = 0) uniform sampler2D material_texture;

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
