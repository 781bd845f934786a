// Shared by the radix sort's passes: the digit size, the tile each workgroup
// owns, and the O(1) ranking of a key among the equal digits of its subgroup.
// CPU twin: src/gpu/sort.rs (radix_sort_cpu).
#ifndef TOPOCAST_SORT_DIGITS_GLSL
#define TOPOCAST_SORT_DIGITS_GLSL

#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_ballot : require

// The host sizes these (src/gpu/sort.rs: SortShape): the workgroup is eight
// subgroups of the device's smallest size, so the per-subgroup digit counts
// of the scatter fit in a few KiB at any subgroup size.
layout(local_size_x = 256, local_size_x_id = 0) in;
const uint WORKGROUP_SIZE = gl_WorkGroupSize.x;
layout(constant_id = 1) const uint MAX_SUBGROUPS = 8u;
// 8-bit digits; 4 where shared memory cannot hold 2^8 counts per subgroup.
layout(constant_id = 2) const uint DIGIT_BITS = 8u;
const uint RADIX = 1u << DIGIT_BITS;

// Keys per workgroup: large enough that the histogram (RADIX counts per tile)
// stays at 1/16 word per key, small enough for many workgroups.
const uint TILE = 16384u;

// The lanes of this subgroup whose digit equals this lane's (only `valid`
// lanes take part): one ballot per digit bit.
uvec4 digit_peers(uint digit, bool valid) {
    uvec4 peers = subgroupBallot(valid);
    for (uint b = 0u; b < DIGIT_BITS; ++b) {
        bool set = ((digit >> b) & 1u) != 0u;
        uvec4 lanes = subgroupBallot(set);
        peers &= set ? lanes : ~lanes;
    }
    return peers;
}

#endif
