#version 460
// Each node's range in the sorted influence cache of the LOD particles.
// CPU twin: src/octree/cpu.rs (lod_ranges).
#include "common.glsl"
layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) buffer Nodes { OctreeNode nodes[]; };
layout(std430, set = 0, binding = 1) readonly buffer LodOccupied { uint lod_keys[]; };
layout(std430, set = 0, binding = 2) readonly buffer LodOccupiedStart { uint lod_start[]; };
layout(std430, set = 0, binding = 3) readonly buffer Counters { uint counters[]; };

DEFINE_LOWER_BOUND(lower_bound_lod, lod_keys)

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= counters[C_NODES]) return;
    uint key = nodes[i].key;
    uint n = counters[C_LOD_OCCUPIED];
    uint u = lower_bound_lod(key, n);
    if (u < n && lod_keys[u] == key) {
        uint end = u + 1u < n ? lod_start[u + 1u] : counters[C_LOD_ENTRIES];
        nodes[i].lod_start = lod_start[u];
        nodes[i].lod_count = end - lod_start[u];
    }
}
