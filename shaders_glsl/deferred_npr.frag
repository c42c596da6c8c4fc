#version 450
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

// npr's deferred shading pass (deferred.glsl).
#define SHADE npr_colour
#include "deferred.glsl"
