// Workgroup-wide exclusive prefix sums built from subgroup scans combined
// through shared memory. Correct at any subgroup size that divides the
// workgroup size; it never waits on another workgroup.
//
// Threads are ranked by (gl_SubgroupID, gl_SubgroupInvocationID), not by
// gl_LocalInvocationIndex, because Vulkan does not promise that subgroups are
// contiguous runs of local indices. Callers load element `scan_rank()`.
#ifndef TOPOCAST_SUBGROUP_SCAN_GLSL
#define TOPOCAST_SUBGROUP_SCAN_GLSL

#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require

#ifndef SCAN_MAX_SUBGROUPS
#define SCAN_MAX_SUBGROUPS 128
#endif

shared uvec4 scan_subgroup_totals[SCAN_MAX_SUBGROUPS];

uint scan_rank() {
    return gl_SubgroupID * gl_SubgroupSize + gl_SubgroupInvocationID;
}

// Exclusive prefix of `value` over the workgroup in scan_rank() order;
// `total` receives the sum over the whole workgroup. All threads must call it.
uvec4 workgroup_exclusive_add(uvec4 value, out uvec4 total) {
    uvec4 prefix = subgroupExclusiveAdd(value);
    uvec4 sub_total = subgroupAdd(value);
    if (subgroupElect()) scan_subgroup_totals[gl_SubgroupID] = sub_total;
    barrier();
    uvec4 before = uvec4(0u);
    uvec4 all = uvec4(0u);
    for (uint s = 0u; s < gl_NumSubgroups; ++s) {
        uvec4 t = scan_subgroup_totals[s];
        if (s < gl_SubgroupID) before += t;
        all += t;
    }
    barrier(); // the totals may be overwritten by the next call
    total = all;
    return before + prefix;
}

uint workgroup_exclusive_add(uint value, out uint total) {
    uvec4 t4;
    uvec4 r = workgroup_exclusive_add(uvec4(value, 0u, 0u, 0u), t4);
    total = t4.x;
    return r.x;
}

#endif
