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
layout(constant_id = 3) const int DIRECTIONAL_LIGHTS = 0;   // bit i set: light i is directional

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

// Light vector toward light i from world point P. Which lights are directional
// is a specialization constant, so the test folds away and each light costs
// one normalize (llvmpipe shades every pixel of a 4x4 stamp: ALU is the frame).
vec3 light_direction(int i, vec3 P) {
    vec3 light = frame.lights[i].position.xyz;
    return ((DIRECTIONAL_LIGHTS >> i) & 1) != 0 ? normalize(light) : normalize(light - P);
}

// max(N·H, 0)^shininess; pow(0, 0) is undefined in GLSL, the formula's x^0 is 1.
float highlight(float cos_delta) {
    float shininess = object.params.x;
    return shininess > 0.0 ? pow(cos_delta, shininess) : 1.0;
}

// The contract's Blinn-Phong sum over lights, with the material's kd and ka
// already multiplied by the texture:
//     colour = Σ ka·La + (kd·max(N·L, 0) + ks·max(N·H, 0)^shininess)·Le
vec3 blinn_phong(vec3 N, vec3 P, vec3 V, vec3 kd, vec3 ka) {
    vec3 colour = vec3(0.0);
    for (int i = 0; i < LIGHT_COUNT; ++i) {
        vec3 L = light_direction(i, P);
        vec3 H = normalize(L + V);
        colour += ka * frame.lights[i].La.rgb
                + (kd * max(dot(N, L), 0.0) + object.ks.rgb * highlight(max(dot(N, H), 0.0)))
                  * frame.lights[i].Le.rgb;
    }
    return colour;
}

// The same sum split in two for Gouraud, whose texture is sampled per pixel
// after interpolation: colour = texture · ambient_diffuse + specular.
void blinn_phong_split(vec3 N, vec3 P, vec3 V, out vec3 ambient_diffuse, out vec3 specular) {
    ambient_diffuse = vec3(0.0);
    specular = vec3(0.0);
    for (int i = 0; i < LIGHT_COUNT; ++i) {
        vec3 L = light_direction(i, P);
        vec3 H = normalize(L + V);
        ambient_diffuse += object.ka.rgb * frame.lights[i].La.rgb
                         + object.kd.rgb * max(dot(N, L), 0.0) * frame.lights[i].Le.rgb;
        specular += object.ks.rgb * highlight(max(dot(N, H), 0.0)) * frame.lights[i].Le.rgb;
    }
}
