// The shading models' colours at a world point, shared by the forward fragment shaders
// (phong.frag, npr.frag: the interpolated normal) and the deferred shading pass
// (deferred.glsl: the exact surface's normal at the pixel). N is the unit normal of
// the side the camera sees (two-sided lighting flips it on a back face), P the world
// point, texture_rgb the material texture's colour there. Include after common.glsl.

// Blinn-Phong (common.glsl's blinn_phong), kd and ka multiplied by the texture.
vec3 phong_colour(vec3 N, vec3 P, vec3 texture_rgb) {
    vec3 V = normalize(eye_position() - P);
    vec3 color = blinn_phong(N, P, V, material_kd() * texture_rgb, material_ka() * texture_rgb);
    return clamp(color, 0.0, 1.0);
}

// The seed's toon shader: two tones from the first light, black silhouettes.
vec3 npr_colour(vec3 N, vec3 P, vec3 texture_rgb) {
    vec3 V = normalize(eye_position() - P);
    vec3 L = light_direction(0, P);
    float tone = dot(N, L) > 0.5 ? 1.0 : 0.5;
    vec3 kd = material_kd() * texture_rgb;
    vec3 color = abs(dot(N, V)) < 0.2 ? vec3(0.0) : tone * kd;
    return clamp(color, 0.0, 1.0);
}
