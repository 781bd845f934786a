#version 460
// LSD radix sort, pass 1 of 3 per digit: each workgroup counts the digits of
// its tile. Counts go digit-major, histogram[digit * tile_count + tile], so
// that one exclusive scan of the whole array gives every (digit, tile) its
// stable output offset. Within a subgroup, equal digits are counted once
// (ballots), so a key costs one shared atomic at most.
// CPU twin: src/gpu/sort.rs (radix_sort_cpu).
#include "shared/types.glsl"
#include "sort/digits.glsl"

layout(std430, set = 0, binding = 0) readonly buffer Keys { uint keys[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Histogram { uint histogram[]; };
layout(std430, set = 0, binding = 2) readonly buffer Control { SortControl control; };

layout(push_constant) uniform Push {
    uint shift;
    uint digit_mask;
} pc;

shared uint tile_count_of[RADIX];

void main() {
    uint count = control.count.x;
    uint tile_count = control.count.y;
    uint tile = gl_WorkGroupID.x;
    for (uint d = gl_LocalInvocationIndex; d < RADIX; d += WORKGROUP_SIZE) tile_count_of[d] = 0u;
    barrier();
    uint begin = tile * TILE;
    uint end = min(begin + TILE, count);
    // The counts do not depend on the order, so the workgroup strides.
    for (uint base = begin; base < end; base += WORKGROUP_SIZE) {
        uint i = base + gl_LocalInvocationIndex;
        bool valid = i < end;
        uint digit = valid ? (keys[i] >> pc.shift) & pc.digit_mask : 0u;
        uvec4 peers = digit_peers(digit, valid);
        if (valid && subgroupBallotFindLSB(peers) == gl_SubgroupInvocationID)
            atomicAdd(tile_count_of[digit], subgroupBallotBitCount(peers));
    }
    barrier();
    for (uint d = gl_LocalInvocationIndex; d < RADIX; d += WORKGROUP_SIZE)
        histogram[d * tile_count + tile] = tile_count_of[d];
}
