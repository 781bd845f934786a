#version 460
// Step 1b: the octree's frame from the reduced bounds. The root cube starts at
// the supports' min corner; its edge L is the largest extent rounded up to a
// power of two, so that every node edge and its inverse are exact; the leaf depth D
// is the deepest level whose node edge still holds the smallest support's diameter,
// capped at the maximum depth. CPU twin: src/octree/cpu.rs (octree_setup).
#include "common.glsl"
layout(local_size_x = 1) in;

layout(std430, set = 0, binding = 0) readonly buffer BoundsBuf { Bounds bounds; };
layout(std430, set = 0, binding = 1) writeonly buffer ParamsBuf { OctreeParams params; };
layout(std430, set = 0, binding = 2) buffer Counters { uint counters[]; };

layout(push_constant) uniform Push {
    uint max_depth;
    uint expected_depth;   // the depth the host sized the sort passes for
    uint particles;
} pc;

void main() {
    Bounds b = bounds;
    vec3 extent = max(b.hi.xyz - b.lo.xyz, vec3(0.0));
    float edge = max(extent.x, max(extent.y, extent.z));
    bool empty = b.count.x == 0u || !(edge > 0.0);
    if (empty) edge = 1.0;
    int e;
    float m = frexp(edge, e);            // edge = m 2^e, m in [0.5, 1)
    if (m == 0.5) e -= 1;                // already a power of two
    edge = ldexp(1.0, e);
    uint depth = 0u;
    float h_min = b.hi.w;
    while (!empty && depth < pc.max_depth && ldexp(edge, -int(depth + 1u)) >= 2.0 * h_min) ++depth;
    params.origin_edge = vec4(empty ? vec3(0.0) : b.lo.xyz, edge);
    params.inv_edge = vec4(ldexp(1.0, -e), 0.0, 0.0, 0.0);
    params.depth = uvec4(depth, pc.max_depth, pc.particles, 0u);
    counters[C_PARTICLES] = pc.particles;
    if (depth > pc.expected_depth) atomicOr(counters[C_OVERFLOW], OVERFLOW_DEPTH);
}
