#version 450

// Full-screen compositing of the transparency passes (the blend state does the
// rest: see Renderer's pass functions). Inputs are read texel for texel.
#define COMPOSITE_COPY 0        // the source as it is: premultiplied colour and coverage
#define COMPOSITE_OIT 1         // resolve weighted blended OIT (McGuire & Bavoil 2013)

layout(constant_id = 0) const int COMPOSITE = COMPOSITE_COPY;

layout(set = 1, binding = 0) uniform sampler2D source;      // accumulation (OIT) or a peeled layer / sum
layout(set = 2, binding = 0) uniform sampler2D revealage;   // OIT only: product of (1 - alpha)

layout(location = 0) out vec4 out_color;

void main() {
    ivec2 pixel = ivec2(gl_FragCoord.xy);
    vec4 value = texelFetch(source, pixel, 0);
    if (COMPOSITE == COMPOSITE_OIT) {
        float reveal = texelFetch(revealage, pixel, 0).r;
        // The weighted average colour, covering 1 - revealage of the pixel;
        // blended src alpha, 1 - src alpha over the opaque image.
        out_color = vec4(value.rgb / max(value.a, 1e-5), 1.0 - reveal);
    } else {
        out_color = value;
    }
}
