#version 460
// Exclusive prefix sum, pass 1 (reduce-then-scan): each workgroup scans a block
// of 1024 uints in place and writes the block's total. src/gpu/scan.rs scans the
// totals the same way one level up and adds them back with
// scan/add_block_offsets.comp. No workgroup waits on another.
#include "shared/subgroup_scan.glsl"
#include "shared/types.glsl"

layout(local_size_x = 256) in;
const uint ITEMS = 4u;
const uint BLOCK = 1024u;

layout(std430, set = 0, binding = 0) buffer Data { uint data[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Totals { uint totals[]; };
layout(std430, set = 0, binding = 2) buffer Control { ScanControl control; };

layout(push_constant) uniform Push {
    uint level;
} pc;

void main() {
    uint count = control.levels[pc.level].count.x;
    uint base = gl_WorkGroupID.x * BLOCK + scan_rank() * ITEMS;
    uint v[ITEMS];
    uint local_sum = 0u;
    for (uint k = 0u; k < ITEMS; ++k) {
        uint i = base + k;
        v[k] = i < count ? data[i] : 0u;
        local_sum += v[k];
    }
    uint total;
    uint running = workgroup_exclusive_add(local_sum, total);
    for (uint k = 0u; k < ITEMS; ++k) {
        uint i = base + k;
        if (i < count) data[i] = running;
        running += v[k];
    }
    if (gl_LocalInvocationIndex == 0u) {
        totals[gl_WorkGroupID.x] = total;
        if (count <= BLOCK) control.total = uvec4(total, 0u, 0u, 0u);   // the top level: the grand total
    }
}
