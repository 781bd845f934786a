#version 460
// Zhou's neighbour links, top-down one level per dispatch: for node t, child c
// of parent p, neighbour j is child lut_child(c, j) of p's neighbour
// lut_parent(c, j), or NONE when that node has no children (case 2 of the
// paper's traversal then climbs the parent links). CPU twin: src/octree/cpu.rs.
#include "common.glsl"
layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer Nodes { OctreeNode nodes[]; };
layout(std430, set = 0, binding = 1) buffer Neighbours { uint neighbours[]; };
layout(std430, set = 0, binding = 2) readonly buffer Counters { uint counters[]; };

layout(push_constant) uniform Push {
    uint level;   // >= 1
} pc;

void main() {
    uint first = 1u + 8u * counters[C_LEVEL_BEGIN + pc.level - 1u];
    uint last = 1u + 8u * counters[C_LEVEL_BEGIN + pc.level];
    uint t = first + gl_GlobalInvocationID.x;
    if (t >= last || t >= counters[C_NODES]) return;
    uint p = nodes[t].parent;
    uint c = (t - 1u) & 7u;
    for (uint j = 0u; j < 27u; ++j) {
        uint q = neighbours[27u * p + lut_parent(c, j)];
        uint fc = q == NONE ? NONE : nodes[q].first_child;
        neighbours[27u * t + j] = fc == NONE ? NONE : fc + lut_child(c, j);
    }
}
