// What a surface fragment shader writes, chosen per pipeline by the PASS
// specialization constant (constant_id 4: PASS_COLOUR except in the oit and
// peel transparency passes, so every other pipeline compiles to exactly the
// plain colour write).
#define PASS_COLOUR 0      // colour and opacity, for the fixed-function blend (sorted, unsorted, opaque)
#define PASS_OIT 1         // weighted blended OIT: accumulation (location 0) + revealage (location 1)
#define PASS_PEEL 2        // depth peeling: the nearest fragment behind the previous layer, premultiplied

layout(constant_id = 4) const int PASS = PASS_COLOUR;

layout(location = 0) out vec4 out_color;
// Only the OIT pass has a second colour attachment; elsewhere this is never written.
layout(location = 1) out vec4 out_revealage;
// Depth of the previous peeled layer (set 2; a dummy texture outside depth peeling).
layout(set = 2, binding = 0) uniform sampler2D previous_layer_depth;

// Depth peeling: discard every fragment at or in front of the previous layer;
// the depth test (writing depth) then keeps the nearest of the rest.
// depth_peel.y is +1 (standard depth) or -1 (reversed); depth_peel.x is one
// step of a UNORM depth format (0 for d32f), since the stored depth is
// gl_FragCoord.z rounded. Called after shading, not before: the shading's
// derivatives (flat normals, texture LOD) need every invocation of the quad.
void peel_previous_layer() {
    float previous = texelFetch(previous_layer_depth, ivec2(gl_FragCoord.xy), 0).r;
    if (frame.depth_peel.y * (gl_FragCoord.z - previous) <= frame.depth_peel.x) discard;
}

// McGuire & Bavoil 2013, equation (9): a weight falling with view distance so
// nearer surfaces dominate the weighted average; clamped to keep RGBA16F finite.
float oit_weight(float alpha) {
    float distance = 1.0 / gl_FragCoord.w;   // w_clip = view distance along the axis
    float falloff = 10.0 / (1e-5 + pow(distance / 5.0, 2.0) + pow(distance / 200.0, 6.0));
    return alpha * clamp(falloff, 1e-2, 3e3);
}

void write_fragment(vec3 colour, float alpha) {
    if (PASS == PASS_PEEL) {
        peel_previous_layer();
        out_color = vec4(colour * alpha, alpha);
    } else if (PASS == PASS_OIT) {
        float w = oit_weight(alpha);
        out_color = vec4(colour * alpha, alpha) * w;   // blended ONE, ONE: sums
        out_revealage = vec4(alpha);                   // blended ZERO, 1 - src: product of (1 - alpha)
    } else {
        out_color = vec4(colour, alpha);
    }
}
