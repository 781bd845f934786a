#version 460
// After the merges, each internal node's near fill: the least fill of it and
// its 26 neighbours at its level (a neighbour the level lacks counts 0, one
// home to a particle 1, as in octree/lod_merge.comp). An error tolerance reads LOD
// particles only where the slab's nodes have a near fill of at least 1 - E:
// a node or more inside the fluid, where the edge fade leaves exact and LOD
// samples alike fully opaque, so only their values differ (and the value
// range bounds those). A node's own fill alone let a LOD particle of a full
// node beside the free surface spread past it (a thin column's silhouette
// grew by a pixel). CPU twin: src/octree/cpu.rs (lod_near).
#include "common.glsl"
layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer Nodes { OctreeNode nodes[]; };
layout(std430, set = 0, binding = 1) readonly buffer Neighbours { uint neighbours[]; };
layout(std430, set = 0, binding = 2) readonly buffer InternalNode { uint internal_node[]; };
layout(std430, set = 0, binding = 3) readonly buffer EntryValues { uint entry_values[]; };
layout(std430, set = 0, binding = 4) buffer LodFills { vec2 lod_fill[]; };   // x: the node's fill, y: its near fill (written here)
layout(std430, set = 0, binding = 5) readonly buffer Counters { uint counters[]; };

void main() {
    uint r = gl_GlobalInvocationID.x;
    if (r >= counters[C_INTERNAL]) return;
    uint t = internal_node[r];
    float near = 1.0;
    for (uint j = 0u; j < 27u; ++j) {
        uint m = neighbours[27u * t + j];
        float f = 0.0;
        if (m != NONE) {
            OctreeNode n = nodes[m];
            for (uint e = n.own_start; e < n.own_start + n.own_count; ++e) {
                if ((entry_values[e] & HOME_FLAG) != 0u) { f = 1.0; break; }
            }
            if (f == 0.0 && n.first_child != NONE) f = lod_fill[(n.first_child - 1u) / 8u].x;
        }
        near = min(near, f);
    }
    lod_fill[r].y = near;
}
