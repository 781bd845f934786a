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
shared uvec4 scan_workgroup_total;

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
    // One subgroup scans the subgroup totals, a subgroup's width at a time,
    // so each invocation then reads one prefix: O(1) shared reads per item.
    if (gl_SubgroupID == 0u) {
        uvec4 carry = uvec4(0u);
        for (uint base = 0u; base < gl_NumSubgroups; base += gl_SubgroupSize) {
            uint s = base + gl_SubgroupInvocationID;
            uvec4 t = s < gl_NumSubgroups ? scan_subgroup_totals[s] : uvec4(0u);
            uvec4 before_in_round = subgroupExclusiveAdd(t);
            if (s < gl_NumSubgroups) scan_subgroup_totals[s] = carry + before_in_round;
            carry += subgroupAdd(t);
        }
        if (subgroupElect()) scan_workgroup_total = carry;
    }
    barrier();
    uvec4 before = scan_subgroup_totals[gl_SubgroupID];
    total = scan_workgroup_total;
    barrier(); // the totals may be overwritten by the next call
    return before + prefix;
}

uint workgroup_exclusive_add(uint value, out uint total) {
    uvec4 t4;
    uvec4 r = workgroup_exclusive_add(uvec4(value, 0u, 0u, 0u), t4);
    total = t4.x;
    return r.x;
}

#endif
