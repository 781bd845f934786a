#version 460
// Step 6: the node array. Node 0 is the root; the 8 children of the internal
// node of rank r in A are nodes 1 + 8 r .. 8 + 8 r, so siblings are
// contiguous and every level is sorted by key. Each node finds its children
// (is it in A?) and its influence range (is it occupied?) by binary search.
// CPU twin: src/octree/cpu.rs (nodes).
#include "common.glsl"
layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer Internal { uint internal_keys[]; };
layout(std430, set = 0, binding = 1) buffer InternalNode { uint internal_node[]; };
layout(std430, set = 0, binding = 2) readonly buffer Occupied { uint occupied_keys[]; };
layout(std430, set = 0, binding = 3) readonly buffer OccupiedStart { uint occupied_start[]; };
layout(std430, set = 0, binding = 4) writeonly buffer Nodes { OctreeNode nodes[]; };
layout(std430, set = 0, binding = 5) writeonly buffer Neighbours { uint neighbours[]; };
layout(std430, set = 0, binding = 6) readonly buffer Counters { uint counters[]; };

layout(push_constant) uniform Push {
    uint pass;   // 0: internal_node of each rank in A; 1: the nodes
} pc;

DEFINE_LOWER_BOUND(lower_bound_internal, internal_keys)
DEFINE_LOWER_BOUND(lower_bound_occupied, occupied_keys)

void main() {
    uint i = gl_GlobalInvocationID.x;
    uint a = counters[C_INTERNAL];
    if (pc.pass == 0u) {
        if (i >= a) return;
        uint key = internal_keys[i];
        if (key == 1u) { internal_node[i] = 0u; return; }
        uint r = lower_bound_internal(key >> 3u, a);
        internal_node[i] = 1u + 8u * r + (key & 7u);
        return;
    }
    if (i >= counters[C_NODES]) return;
    OctreeNode n;
    if (i == 0u) {
        n.key = 1u;
        n.parent = NONE;
        n.level = 0u;
        for (uint j = 0u; j < 27u; ++j) neighbours[j] = j == 13u ? 0u : NONE;
    } else {
        uint r = (i - 1u) / 8u;
        uint parent_key = internal_keys[r];
        n.key = (parent_key << 3u) | ((i - 1u) & 7u);
        n.parent = internal_node[r];
        n.level = key_level(parent_key) + 1u;
    }
    uint rc = lower_bound_internal(n.key, a);
    n.first_child = (rc < a && internal_keys[rc] == n.key) ? 1u + 8u * rc : NONE;
    uint u_count = counters[C_OCCUPIED];
    uint u = lower_bound_occupied(n.key, u_count);
    n.own_start = 0u;
    n.own_count = 0u;
    if (u < u_count && occupied_keys[u] == n.key) {
        uint end = u + 1u < u_count ? occupied_start[u + 1u] : counters[C_ENTRIES];
        n.own_start = occupied_start[u];
        n.own_count = end - occupied_start[u];
    }
    n.lod_start = 0u;
    n.lod_count = 0u;
    nodes[i] = n;
}
