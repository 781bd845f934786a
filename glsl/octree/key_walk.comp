#version 460
// The node-cache walk and descent of raycast/tc.comp (octree/key_stack.glsl)
// at given points, for tests/octree.rs to compare with the CPU twin
// (src/octree/cpu.rs: walk, descend). One workgroup per query; its first
// subgroup builds the point's key stack (appendix A) and walks.
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_ballot : require
#include "octree/common.glsl"
layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer ParamsBuf { OctreeParams tree_block; };
// The octree's frame, read once into a private copy at the start of main: a
// storage-buffer read inside the slab loops would be repeated at every use
// (lavapipe reads storage buffers invocation by invocation).
OctreeParams tree;
// Read as raycast/tc.comp reads them: uniform texel buffers.
layout(set = 0, binding = 1) uniform usamplerBuffer node_texels;      // OctreeNode, 2 texels each
layout(set = 0, binding = 2) uniform usamplerBuffer neighbour_texels; // 27 per node
// xyz: the point; w: (target level) | (start node << 8), as float bits of a uint.
layout(std430, set = 0, binding = 3) readonly buffer Queries { uvec4 queries[]; };
// x: walk from the start node, y: descent from the root, z: the stack's key at the target level, w: walk steps.
layout(std430, set = 0, binding = 4) writeonly buffer Results { uvec4 results[]; };

OctreeNode octree_node(uint i) {
    uvec4 a = texelFetch(node_texels, int(2u * i)), b = texelFetch(node_texels, int(2u * i + 1u));
    return OctreeNode(a.x, a.y, a.z, a.w, b.x, b.y, b.z, b.w);
}
uint octree_neighbour(uint i) { return texelFetch(neighbour_texels, int(i)).x; }

#include "octree/key_stack.glsl"

layout(push_constant) uniform Push { uint count; } pc;

void main() {
    tree = tree_block;
    uint q = gl_WorkGroupID.x;
    if (q >= pc.count || gl_SubgroupID != 0u) return;
    uvec4 query = queries[q];
    vec3 x = uintBitsToFloat(query.xyz);
    uint target = query.w & 0xFFu;
    uint start = query.w >> 8u;
    uint depth = tree.depth.x;
    uvec3 mc = uvec3(node_coords(tree, x, depth));
    // The whole subgroup builds the stack and walks in step.
    build_key_stack(mc, depth);
    uint steps = 0u, descent_steps = 0u;
    uint walked = walk_key_stack(start, mc, target, depth, steps);
    uint descended = descend_key_stack(target, descent_steps);
    uint key = stack_key(min(target, KEY_STACK_LEVELS - 1u));
    if (subgroupElect()) results[q] = uvec4(walked, descended, key, steps);
}
