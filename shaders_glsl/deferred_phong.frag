#version 450
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

// phong's deferred shading pass (deferred.glsl).
#define SHADE phong_colour
#include "deferred.glsl"
