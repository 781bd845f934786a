#version 460
// Step 1 of the octree construction and of the basic grid: bounding box of the
// particles' supports, a parallel reduction. Pass 1 of 2: one partial per
// workgroup. Slots with h <= 0 are empty and skipped. CPU twin: src/gpu/bounds.rs (bounds_reduce).
#include "combine.glsl"

layout(local_size_x = 256) in;

layout(std430, set = 0, binding = 0) readonly buffer Particles { vec4 pos_h[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Partials { Bounds partials[]; };

layout(push_constant) uniform Push {
    uint count;
    uint per_workgroup;   // particles each workgroup reduces
} pc;

void main() {
    vec4 lo = BOUNDS_EMPTY_LO;
    vec4 hi = BOUNDS_EMPTY_HI;
    uint n = 0u;
    uint begin = gl_WorkGroupID.x * pc.per_workgroup;
    uint end = min(begin + pc.per_workgroup, pc.count);
    for (uint i = begin + gl_LocalInvocationIndex; i < end; i += gl_WorkGroupSize.x) {
        vec4 p = pos_h[i];
        // h <= 0 marks an empty slot (a removed or not yet emitted simulation particle).
        if (!(p.w > 0.0)) continue;
        lo = vec4(min(lo.xyz, p.xyz - p.w), max(lo.w, p.w));
        hi = vec4(max(hi.xyz, p.xyz + p.w), min(hi.w, p.w));
        n += 1u;
    }
    Bounds b = bounds_workgroup_reduce(lo, hi, n);
    if (gl_LocalInvocationIndex == 0u) partials[gl_WorkGroupID.x] = b;
}
