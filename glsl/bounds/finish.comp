#version 460
// Pass 2 of the bounding-box reduction: one workgroup folds the partials.
// CPU twin: src/gpu/bounds.rs (bounds_reduce).
#include "combine.glsl"

layout(local_size_x = 256) in;

layout(std430, set = 0, binding = 0) readonly buffer Partials { Bounds partials[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Result { Bounds bounds; };

layout(push_constant) uniform Push {
    uint partial_count;
} pc;

void main() {
    vec4 lo = BOUNDS_EMPTY_LO;
    vec4 hi = BOUNDS_EMPTY_HI;
    uint n = 0u;
    for (uint i = gl_LocalInvocationIndex; i < pc.partial_count; i += gl_WorkGroupSize.x) {
        Bounds p = partials[i];
        lo = vec4(min(lo.xyz, p.lo.xyz), max(lo.w, p.lo.w));
        hi = vec4(max(hi.xyz, p.hi.xyz), min(hi.w, p.hi.w));
        n += p.count.x;
    }
    Bounds b = bounds_workgroup_reduce(lo, hi, n);
    if (gl_LocalInvocationIndex == 0u) bounds = b;
}
