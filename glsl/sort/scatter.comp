#version 460
// LSD radix sort, pass 3 of 3 per digit: each workgroup moves its tile's keys
// and values to their stable positions. Each subgroup owns a contiguous run
// of the tile: it counts its digits, the workgroup turns the counts into
// per-(subgroup, digit) offsets from the scanned histogram, and the subgroup
// walks its run again, each key placed at its digit's offset plus its rank
// among the equal digits before it in the subgroup (ballots: O(1) per key, no
// workgroup scan).
// CPU twin: src/gpu/sort.rs (radix_sort_cpu).
#extension GL_KHR_shader_subgroup_shuffle : require
#include "shared/types.glsl"
#include "sort/digits.glsl"

layout(std430, set = 0, binding = 0) readonly buffer KeysIn { uint keys_in[]; };
layout(std430, set = 0, binding = 1) readonly buffer ValuesIn { uint values_in[]; };
layout(std430, set = 0, binding = 2) writeonly buffer KeysOut { uint keys_out[]; };
layout(std430, set = 0, binding = 3) writeonly buffer ValuesOut { uint values_out[]; };
layout(std430, set = 0, binding = 4) readonly buffer Offsets { uint offsets[]; };
layout(std430, set = 0, binding = 5) readonly buffer Control { SortControl control; };

layout(push_constant) uniform Push {
    uint shift;
    uint digit_mask;
} pc;

// Per subgroup and digit: first its count, then its next output position.
shared uint subgroup_digit[MAX_SUBGROUPS * RADIX];

void main() {
    uint count = control.count.x;
    uint tile_count = control.count.y;
    uint tile = gl_WorkGroupID.x;
    uint subgroups = gl_NumSubgroups;
    for (uint k = gl_LocalInvocationIndex; k < subgroups * RADIX; k += WORKGROUP_SIZE)
        subgroup_digit[k] = 0u;
    barrier();

    uint run = TILE / subgroups;
    uint run_begin = tile * TILE + gl_SubgroupID * run;
    uint run_end = min(run_begin + run, count);
    uint row = gl_SubgroupID * RADIX;
    uint lane = gl_SubgroupInvocationID;

    for (uint base = run_begin; base < run_end; base += gl_SubgroupSize) {
        uint i = base + lane;
        bool valid = i < run_end;
        uint digit = valid ? (keys_in[i] >> pc.shift) & pc.digit_mask : 0u;
        uvec4 peers = digit_peers(digit, valid);
        if (valid && subgroupBallotFindLSB(peers) == lane)
            subgroup_digit[row + digit] += subgroupBallotBitCount(peers);
        subgroupBarrier();
    }
    barrier();

    // Counts to offsets: digit-major over the subgroups, from the tile's base.
    for (uint d = gl_LocalInvocationIndex; d < RADIX; d += WORKGROUP_SIZE) {
        uint next = offsets[d * tile_count + tile];
        for (uint s = 0u; s < subgroups; ++s) {
            uint c = subgroup_digit[s * RADIX + d];
            subgroup_digit[s * RADIX + d] = next;
            next += c;
        }
    }
    barrier();

    for (uint base = run_begin; base < run_end; base += gl_SubgroupSize) {
        uint i = base + lane;
        bool valid = i < run_end;
        uint key = valid ? keys_in[i] : 0u;
        uint digit = (key >> pc.shift) & pc.digit_mask;
        uvec4 peers = digit_peers(digit, valid);
        uint leader = valid ? subgroupBallotFindLSB(peers) : lane;
        uint first = 0u;
        if (valid && leader == lane) {
            first = subgroup_digit[row + digit];
            subgroup_digit[row + digit] = first + subgroupBallotBitCount(peers);
        }
        first = subgroupShuffle(first, leader);
        if (valid) {
            uint dst = first + subgroupBallotExclusiveBitCount(peers);
            keys_out[dst] = key;
            values_out[dst] = values_in[i];
        }
        subgroupBarrier();
    }
}
