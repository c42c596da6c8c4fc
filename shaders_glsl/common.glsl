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

// Folding (constant_id 5 = FOLDED, values from constant_id 6 on): when the
// renderer has seen a value stay put across frames it compiles it into the
// pipeline, and the compiler folds whole products (ka·La, kd·Le, ks·Le, the
// eye) into the code. On lavapipe the same shader reading these values from
// uniform buffers costs markedly more per pixel (measured in docs/performance.md).
// The uniform blocks stay authoritative: a group whose bit is clear reads them.
#define FOLD_MATERIAL 1
#define FOLD_LIGHTS 2
#define FOLD_EYE 4
#define MAX_FOLDED_LIGHTS 4
layout(constant_id = 5) const int FOLDED = 0;
layout(constant_id = 6) const float EYE_X = 0.0;
layout(constant_id = 7) const float EYE_Y = 0.0;
layout(constant_id = 8) const float EYE_Z = 0.0;
layout(constant_id = 9) const float KD_R = 0.0;
layout(constant_id = 10) const float KD_G = 0.0;
layout(constant_id = 11) const float KD_B = 0.0;
layout(constant_id = 12) const float KS_R = 0.0;
layout(constant_id = 13) const float KS_G = 0.0;
layout(constant_id = 14) const float KS_B = 0.0;
layout(constant_id = 15) const float KA_R = 0.0;
layout(constant_id = 16) const float KA_G = 0.0;
layout(constant_id = 17) const float KA_B = 0.0;
layout(constant_id = 18) const float SHININESS = 0.0;
layout(constant_id = 19) const float OPACITY = 1.0;
// Light i's position (or direction) xyz, Le rgb, La rgb: constant_id 20 + 9i ... 28 + 9i.
#define FOLDED_LIGHT(i, id) \
    layout(constant_id = id) const float LIGHT##i##_X = 0.0; \
    layout(constant_id = id + 1) const float LIGHT##i##_Y = 0.0; \
    layout(constant_id = id + 2) const float LIGHT##i##_Z = 0.0; \
    layout(constant_id = id + 3) const float LIGHT##i##_LE_R = 0.0; \
    layout(constant_id = id + 4) const float LIGHT##i##_LE_G = 0.0; \
    layout(constant_id = id + 5) const float LIGHT##i##_LE_B = 0.0; \
    layout(constant_id = id + 6) const float LIGHT##i##_LA_R = 0.0; \
    layout(constant_id = id + 7) const float LIGHT##i##_LA_G = 0.0; \
    layout(constant_id = id + 8) const float LIGHT##i##_LA_B = 0.0;
FOLDED_LIGHT(0, 20)
FOLDED_LIGHT(1, 29)
FOLDED_LIGHT(2, 38)
FOLDED_LIGHT(3, 47)
// FrameData.window_to_world, column c at constant_id 56 + 4c (folded with the eye).
#define FOLDED_COLUMN(c, id) \
    layout(constant_id = id) const float WINDOW_TO_WORLD##c##_X = 0.0; \
    layout(constant_id = id + 1) const float WINDOW_TO_WORLD##c##_Y = 0.0; \
    layout(constant_id = id + 2) const float WINDOW_TO_WORLD##c##_Z = 0.0; \
    layout(constant_id = id + 3) const float WINDOW_TO_WORLD##c##_W = 0.0;
FOLDED_COLUMN(0, 56)
FOLDED_COLUMN(1, 60)
FOLDED_COLUMN(2, 64)
FOLDED_COLUMN(3, 68)

// Where a vertex comes from (constant_id 72): the vertex buffer, or a surface
// evaluated in the vertex shader from the vertex's (u, v) and
// ObjectData.surface_shape (vkpipe/evaluation.py; an animated surface then
// needs no per-frame tessellation or upload).
#define VERTEX_FROM_BUFFER 0
#define VERTEX_FROM_FLAG 1
layout(constant_id = 72) const int VERTEX_SOURCE = VERTEX_FROM_BUFFER;

// The surface the deferred shading pass evaluates exactly at each pixel's (u, v)
// (constant_id 73; surfaces.glsl; a shape's `shading_kind`, 0 for none).
layout(constant_id = 73) const int SURFACE_KIND = 0;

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
    mat4 window_to_world;   // (gl_FragCoord.xyz, 1) -> homogeneous world position (position.glsl)
} frame;

layout(std140, set = 0, binding = 1) uniform ObjectData {
    mat4 mvp;
    mat4 model;
    mat4 normal_matrix;  // inverse transpose of the model's 3x3, in a mat4 for std140 (read as a mat3;
                         // a deferred object's [3] is its screen rectangle in NDC, deferred.vert)
    vec4 kd;
    vec4 ks;
    vec4 ka;
    vec4 params;         // x = shininess, y = opacity, z = the surface's phase (VERTEX_FROM_FLAG)
    vec4 texture_params; // x = the object's index in the scene (the id AOV), y, z = checker squares (w unused)
    vec4 surface_shape;  // VERTEX_FROM_FLAG: W, H, D, K
} object;

// The values the shading reads, folded or from the uniform blocks. After the
// light loop unrolls, i is a constant and the selects below fold away.
vec3 eye_position() {
    return (FOLDED & FOLD_EYE) != 0 ? vec3(EYE_X, EYE_Y, EYE_Z) : frame.eye.xyz;
}
vec3 material_kd() { return (FOLDED & FOLD_MATERIAL) != 0 ? vec3(KD_R, KD_G, KD_B) : object.kd.rgb; }
vec3 material_ks() { return (FOLDED & FOLD_MATERIAL) != 0 ? vec3(KS_R, KS_G, KS_B) : object.ks.rgb; }
vec3 material_ka() { return (FOLDED & FOLD_MATERIAL) != 0 ? vec3(KA_R, KA_G, KA_B) : object.ka.rgb; }
float material_shininess() { return (FOLDED & FOLD_MATERIAL) != 0 ? SHININESS : object.params.x; }
float material_opacity() { return (FOLDED & FOLD_MATERIAL) != 0 ? OPACITY : object.params.y; }

vec3 light_position(int i) {
    if ((FOLDED & FOLD_LIGHTS) == 0) return frame.lights[i].position.xyz;
    return i == 0 ? vec3(LIGHT0_X, LIGHT0_Y, LIGHT0_Z) : i == 1 ? vec3(LIGHT1_X, LIGHT1_Y, LIGHT1_Z)
         : i == 2 ? vec3(LIGHT2_X, LIGHT2_Y, LIGHT2_Z) : vec3(LIGHT3_X, LIGHT3_Y, LIGHT3_Z);
}
vec3 light_Le(int i) {
    if ((FOLDED & FOLD_LIGHTS) == 0) return frame.lights[i].Le.rgb;
    return i == 0 ? vec3(LIGHT0_LE_R, LIGHT0_LE_G, LIGHT0_LE_B) : i == 1 ? vec3(LIGHT1_LE_R, LIGHT1_LE_G, LIGHT1_LE_B)
         : i == 2 ? vec3(LIGHT2_LE_R, LIGHT2_LE_G, LIGHT2_LE_B) : vec3(LIGHT3_LE_R, LIGHT3_LE_G, LIGHT3_LE_B);
}
vec3 light_La(int i) {
    if ((FOLDED & FOLD_LIGHTS) == 0) return frame.lights[i].La.rgb;
    return i == 0 ? vec3(LIGHT0_LA_R, LIGHT0_LA_G, LIGHT0_LA_B) : i == 1 ? vec3(LIGHT1_LA_R, LIGHT1_LA_G, LIGHT1_LA_B)
         : i == 2 ? vec3(LIGHT2_LA_R, LIGHT2_LA_G, LIGHT2_LA_B) : vec3(LIGHT3_LA_R, LIGHT3_LA_G, LIGHT3_LA_B);
}

// Light vector toward light i from world point P. Which lights are directional
// is a specialization constant, so the test folds away and each light costs
// one normalize (llvmpipe shades every pixel of a 4x4 stamp: ALU is the frame).
// A direction arrives normalized by the renderer (folding.light_vector): normalize() of a folded
// constant would be evaluated exactly by the compiler but approximately at
// run time, and folded and unfolded pipelines must draw identical images.
vec3 light_direction(int i, vec3 P) {
    vec3 light = light_position(i);
    return ((DIRECTIONAL_LIGHTS >> i) & 1) != 0 ? light : normalize(light - P);
}

// max(N·H, 0)^shininess; pow(0, 0) is undefined in GLSL, the formula's x^0 is 1.
// Not precise: that was slower (docs/performance.md), and lavapipe draws folded exponents
// of 1, 2 and 4 (where a compiler may use multiplies) bit-identically anyway
// (tests/test_folding.py checks them).
float highlight(float cos_delta) {
    float shininess = material_shininess();
    return shininess > 0.0 ? pow(cos_delta, shininess) : 1.0;
}

// The contract's Blinn-Phong sum over lights, with the material's kd and ka
// already multiplied by the texture:
//     colour = Σ ka·La + (kd·max(N·L, 0) + ks·max(N·H, 0)^shininess)·Le
// The sums are precise (no fused or reordered operations): folded constants
// must round exactly as the same values read from the uniform buffers.
vec3 blinn_phong(vec3 N, vec3 P, vec3 V, vec3 kd, vec3 ka) {
    precise vec3 colour = vec3(0.0);
    for (int i = 0; i < LIGHT_COUNT; ++i) {
        vec3 L = light_direction(i, P);
        vec3 H = normalize(L + V);
        colour += ka * light_La(i)
                + (kd * max(dot(N, L), 0.0) + material_ks() * highlight(max(dot(N, H), 0.0)))
                  * light_Le(i);
    }
    return colour;
}

// The same sum split in two for Gouraud, whose texture is sampled per pixel
// after interpolation: colour = texture · ambient_diffuse + specular.
void blinn_phong_split(vec3 N, vec3 P, vec3 V, out vec3 ambient_diffuse, out vec3 specular) {
    precise vec3 ambient_diffuse_sum = vec3(0.0);
    precise vec3 specular_sum = vec3(0.0);
    for (int i = 0; i < LIGHT_COUNT; ++i) {
        vec3 L = light_direction(i, P);
        vec3 H = normalize(L + V);
        ambient_diffuse_sum += material_ka() * light_La(i)
                             + material_kd() * max(dot(N, L), 0.0) * light_Le(i);
        specular_sum += material_ks() * highlight(max(dot(N, H), 0.0)) * light_Le(i);
    }
    ambient_diffuse = ambient_diffuse_sum;
    specular = specular_sum;
}
