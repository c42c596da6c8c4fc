// Declarations shared by every vkpipe shader (std140).
// Set 0: binding 0 per-frame data, binding 1 one object's data (a dynamic
// uniform buffer: the renderer selects the object with a dynamic offset).
// Set 1: the object's texture (a 1x1 white one when it has none).

#define MAX_LIGHTS 16
#define TEXTURE_NONE 0
#define TEXTURE_CHECKER 1
#define TEXTURE_IMAGE 2

// Specialization constants, set per pipeline: the light loop unrolls and the
// unused texture paths vanish, which halves fragment cost on llvmpipe.
layout(constant_id = 0) const int LIGHT_COUNT = 1;
layout(constant_id = 1) const int TEXTURE_MODE = TEXTURE_NONE;
layout(constant_id = 2) const bool AFFINE_TEXTURE = false;

struct Light {
    vec4 position;   // xyz; w = 1 for a point light, 0 for a direction toward the light
    vec4 Le;         // emitted radiance
    vec4 La;         // ambient radiance
};

layout(std140, set = 0, binding = 0) uniform FrameData {
    vec4 eye;        // world-space camera position
    ivec4 counts;    // x = number of lights (the shaders use LIGHT_COUNT)
    Light lights[MAX_LIGHTS];
    vec4 depth_peel; // x = one depth step (0 for d32f), y = +1 standard / -1 reversed (output.glsl)
} frame;

layout(std140, set = 0, binding = 1) uniform ObjectData {
    mat4 mvp;
    mat4 model;
    mat4 normal_matrix;  // inverse transpose of the model's 3x3, in a mat4 for std140
    vec4 kd;
    vec4 ks;
    vec4 ka;
    vec4 params;         // x = shininess, y = opacity
    vec4 texture_params; // y, z = checker squares along u, v (x, w unused)
} object;

// Light vector toward light i from world point P.
vec3 light_direction(int i, vec3 P) {
    // w is 1 for a point light, 0 for a direction: one normalize serves both
    // (a select between two would evaluate both on a SIMD rasterizer).
    vec4 light = frame.lights[i].position;
    return normalize(light.xyz - P * light.w);
}

// The contract's Blinn-Phong sum over lights, split so a texture can scale
// the ambient and diffuse part: colour = texture * ambient_diffuse + specular.
void blinn_phong(vec3 N, vec3 P, vec3 V, out vec3 ambient_diffuse, out vec3 specular) {
    ambient_diffuse = vec3(0.0);
    specular = vec3(0.0);
    float shininess = object.params.x;
    for (int i = 0; i < LIGHT_COUNT; ++i) {
        vec3 L = light_direction(i, P);
        vec3 H = normalize(L + V);
        float cos_theta = max(dot(N, L), 0.0);
        float cos_delta = max(dot(N, H), 0.0);
        // pow(0, 0) is undefined in GLSL; the formula's x^0 is 1.
        float highlight = shininess > 0.0 ? pow(cos_delta, shininess) : 1.0;
        ambient_diffuse += object.ka.rgb * frame.lights[i].La.rgb + object.kd.rgb * cos_theta * frame.lights[i].Le.rgb;
        specular += object.ks.rgb * highlight * frame.lights[i].Le.rgb;
    }
}
