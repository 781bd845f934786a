#version 460
// Binning step 1: per particle, how many bricks its support's box covers
// (then scanned into each particle's offset). See lattice/common.glsl.
#include "lattice/common.glsl"

layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer PosH { vec4 pos_h[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Counts { uint counts[]; };

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.dims.w) return;
    vec4 p = pos_h[i];
    uvec3 lo, hi;
    bool any_brick = brick_box(p.xyz, p.w, lo, hi);
    uvec3 n = hi - lo + 1u;
    counts[i] = any_brick ? n.x * n.y * n.z : 0u;
}
