// Workgroup reduction of support bounds, shared by both passes of the
// bounding-box reduction (bounds/reduce.comp, bounds/finish.comp).
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#include "shared/types.glsl"

const float BOUNDS_BIG = 3.0e38;
// lo.w carries the largest h (a max), hi.w the smallest h (a min).
const vec4 BOUNDS_EMPTY_LO = vec4(BOUNDS_BIG, BOUNDS_BIG, BOUNDS_BIG, -BOUNDS_BIG);
const vec4 BOUNDS_EMPTY_HI = vec4(-BOUNDS_BIG, -BOUNDS_BIG, -BOUNDS_BIG, BOUNDS_BIG);

shared vec4 s_lo[128];
shared vec4 s_hi[128];
shared uint s_n[128];

// Folds every thread's (lo, hi, n); the result is valid in local invocation 0.
Bounds bounds_workgroup_reduce(vec4 lo, vec4 hi, uint n) {
    lo = vec4(subgroupMin(lo.xyz), subgroupMax(lo.w));
    hi = vec4(subgroupMax(hi.xyz), subgroupMin(hi.w));
    n = subgroupAdd(n);
    if (subgroupElect()) {
        s_lo[gl_SubgroupID] = lo;
        s_hi[gl_SubgroupID] = hi;
        s_n[gl_SubgroupID] = n;
    }
    barrier();
    Bounds b;
    b.lo = s_lo[0];
    b.hi = s_hi[0];
    b.count = uvec4(s_n[0], 0u, 0u, 0u);
    if (gl_LocalInvocationIndex == 0u) {
        for (uint s = 1u; s < gl_NumSubgroups; ++s) {
            b.lo = vec4(min(b.lo.xyz, s_lo[s].xyz), max(b.lo.w, s_lo[s].w));
            b.hi = vec4(max(b.hi.xyz, s_hi[s].xyz), min(b.hi.w, s_hi[s].w));
            b.count.x += s_n[s];
        }
    }
    return b;
}
