#version 460
// Where each level starts among the sorted internal nodes A (their prefixed
// keys order them by level), the node count 1 + 8 |A|, and the indirect
// dispatch arguments of the per-level passes (neighbours top-down, LOD merge
// bottom-up). CPU twin: src/octree/cpu.rs (levels).
#include "common.glsl"
layout(local_size_x = 16) in;

layout(std430, set = 0, binding = 0) readonly buffer Internal { uint internal_keys[]; };
layout(std430, set = 0, binding = 1) buffer Counters { uint counters[]; };
layout(std430, set = 0, binding = 2) writeonly buffer Args { uint args[]; };

layout(push_constant) uniform Push {
    uint node_capacity;
} pc;

DEFINE_LOWER_BOUND(lower_bound_internal, internal_keys)

shared uint s_begin[17];

void main() {
    uint l = gl_LocalInvocationIndex;
    uint a = counters[C_INTERNAL];
    s_begin[l] = l <= 10u ? lower_bound_internal(1u << (3u * l), a) : a;
    if (l == 0u) s_begin[16] = a;
    barrier();
    counters[C_LEVEL_BEGIN + l] = s_begin[l];
    // Neighbours of level l: the children of the internal nodes of level l - 1.
    uint nbr_nodes = l == 0u ? 0u : 8u * (s_begin[l] - s_begin[l - 1u]);
    args[4u * l] = (nbr_nodes + 63u) / 64u;
    args[4u * l + 1u] = 1u;
    args[4u * l + 2u] = 1u;
    // LOD merge of level l: its internal nodes.
    uint lod_nodes = (l < 15u ? s_begin[l + 1u] : a) - s_begin[l];
    args[64u + 4u * l] = (lod_nodes + 63u) / 64u;
    args[64u + 4u * l + 1u] = 1u;
    args[64u + 4u * l + 2u] = 1u;
    if (l == 0u) {
        uint nodes = 1u + 8u * a;
        if (nodes > pc.node_capacity) atomicOr(counters[C_OVERFLOW], OVERFLOW_NODES);
        counters[C_NODES] = min(nodes, pc.node_capacity);
    }
}
