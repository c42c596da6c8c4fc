// Uniform blocks shared by every vkpipe shader (std140).
// Binding 0 holds per-frame data, binding 1 one object's data (a dynamic
// uniform buffer: the renderer selects the object with a dynamic offset).

#define MAX_LIGHTS 16

struct Light {
    vec4 position;   // xyz; w = 1 for a point light, 0 for a direction toward the light
    vec4 Le;         // emitted radiance
    vec4 La;         // ambient radiance
};

layout(std140, set = 0, binding = 0) uniform FrameData {
    vec4 eye;        // world-space camera position
    ivec4 counts;    // x = number of lights
    Light lights[MAX_LIGHTS];
} frame;

layout(std140, set = 0, binding = 1) uniform ObjectData {
    mat4 mvp;
    mat4 model;
    mat4 normal_matrix;  // inverse transpose of the model's 3x3, in a mat4 for std140
    vec4 kd;
    vec4 ks;
    vec4 ka;
    vec4 params;         // x = shininess, y = opacity
} object;
