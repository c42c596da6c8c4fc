// The world position of a fragment, from its window position and depth alone.
//
// The inverse of viewport . projection . view maps (gl_FragCoord.xyz, 1) back
// to the homogeneous world point the fragment samples, so the shaders that
// need only the position (phong, npr) interpolate no position varying: on
// llvmpipe every varying costs per vertex, per triangle set-up and per pixel,
// so many small triangles draw faster with one vec3 fewer (docs/performance.md). lavapipe drops the vertex shader's then unread
// output when it links the stages. Error: the float32 depth's rounding. With
// standard depth a depth step is ~6e-8 and dz/d(depth) ~ z²/near, so the
// position is off by ~6e-8·z/near of the view distance (2e-6 for W2, z/near =
// 30); with reversed depth ~1e-7. The exact-reference tests (test_accuracy.py,
// test_modes_reference.py) hold phong and npr renders to the analytic ray caster.
// The deferred shading pass (deferred.glsl) maps a pixel centre and the depth the
// visibility pass wrote the same way.
vec3 window_world_position(vec3 window) {
    mat4 window_to_world = (FOLDED & FOLD_EYE) != 0
        ? mat4(WINDOW_TO_WORLD0_X, WINDOW_TO_WORLD0_Y, WINDOW_TO_WORLD0_Z, WINDOW_TO_WORLD0_W,
               WINDOW_TO_WORLD1_X, WINDOW_TO_WORLD1_Y, WINDOW_TO_WORLD1_Z, WINDOW_TO_WORLD1_W,
               WINDOW_TO_WORLD2_X, WINDOW_TO_WORLD2_Y, WINDOW_TO_WORLD2_Z, WINDOW_TO_WORLD2_W,
               WINDOW_TO_WORLD3_X, WINDOW_TO_WORLD3_Y, WINDOW_TO_WORLD3_Z, WINDOW_TO_WORLD3_W)
        : frame.window_to_world;
    precise vec4 world = window_to_world * vec4(window, 1.0);
    return world.xyz / world.w;
}

vec3 fragment_world_position() { return window_world_position(gl_FragCoord.xyz); }
