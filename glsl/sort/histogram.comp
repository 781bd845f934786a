#version 460
// LSD radix sort, pass 1 of 3 per digit: each workgroup counts the 4-bit
// digits of its tile of 1024 keys. Counts go digit-major,
// histogram[digit * tile_count + tile], so that one exclusive scan of the whole
// array gives every (digit, tile) its stable output offset.
// CPU twin: src/sort.rs (radix_sort_cpu).
#include "shared/types.glsl"
layout(local_size_x = 256) in;
const uint TILE = 1024u;
const uint RADIX = 16u;

layout(std430, set = 0, binding = 0) readonly buffer Keys { uint keys[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Histogram { uint histogram[]; };
layout(std430, set = 0, binding = 2) readonly buffer Control { SortControl control; };

layout(push_constant) uniform Push {
    uint shift;
} pc;

shared uint s_count[RADIX];

void main() {
    uint count = control.count.x;
    uint tile_count = control.count.y;
    if (gl_LocalInvocationIndex < RADIX) s_count[gl_LocalInvocationIndex] = 0u;
    barrier();
    uint tile = gl_WorkGroupID.x;
    for (uint k = gl_LocalInvocationIndex; k < TILE; k += gl_WorkGroupSize.x) {
        uint i = tile * TILE + k;
        if (i < count) atomicAdd(s_count[(keys[i] >> pc.shift) & (RADIX - 1u)], 1u);
    }
    barrier();
    if (gl_LocalInvocationIndex < RADIX)
        histogram[gl_LocalInvocationIndex * tile_count + tile] = s_count[gl_LocalInvocationIndex];
}
