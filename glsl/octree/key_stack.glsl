// Appendix A: the shuffled-key stack of a point, built in parallel, and the
// node-cache walk and descent that use it. One invocation per level computes
// that level's 3-bit child code at its place in the deepest level's key; a
// subgroup inclusive prefix sum of the codes (disjoint bits, so the sum is
// their concatenation) then gives every level the key of the node there that
// holds the point. A node holds the point exactly when its key is the stack's
// key of its level, and the child towards the point is the stack's next key.
//
// The stack lives in the subgroup's registers: invocation i holds the keys of
// levels i, i + S, i + 2S and i + 3S (S the subgroup size, at least 4), and a
// level's key reaches every invocation by a subgroup broadcast. The walk and
// the descent run on the whole subgroup in uniform control flow (every
// invocation follows the same nodes), so each node is read once per subgroup.
// Used by raycast/tc.comp (the node cache) and octree/key_walk.comp (its test
// against the CPU twin, src/octree/cpu.rs: walk, descend).
// The including shader declares `tree` (OctreeParams) and the functions
// `OctreeNode octree_node(uint)` and `uint octree_neighbour(uint)`.
#ifndef TOPOCAST_KEY_STACK_GLSL
#define TOPOCAST_KEY_STACK_GLSL
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_ballot : require
#include "octree/common.glsl"

const uint KEY_STACK_LEVELS = 16u;
const uint KEY_STACK_ROUNDS = 4u;   // levels per invocation: 16 levels for subgroups of 4 or more
// Four separate words rather than an array: an array of private words may be
// placed in per-invocation scratch memory, which the walk reads at every step.
uint key_stack0, key_stack1, key_stack2, key_stack3;

// Every third bit of v from bit 0, packed (the inverse of the interleave of eq. 2).
uint compact_every_third_bit(uint v) {
    v &= 0x09249249u;
    v = (v ^ (v >> 2u)) & 0x030C30C3u;
    v = (v ^ (v >> 4u)) & 0x0300F00Fu;
    v = (v ^ (v >> 8u)) & 0xFF0000FFu;
    v = (v ^ (v >> 16u)) & 0x000003FFu;
    return v;
}

// A node's coordinates at its level, from its level-prefixed key (no loop).
ivec3 key_coords(uint prefixed) {
    uint key = prefixed ^ (1u << (3u * key_level(prefixed)));
    return ivec3(compact_every_third_bit(key >> 2u), compact_every_third_bit(key >> 1u), compact_every_third_bit(key));
}

// The whole subgroup, in uniform control flow: the key stack of the point
// whose node coordinates at the leaf depth D = `depth` are `mc`.
void build_key_stack(uvec3 mc, uint depth) {
    uint lane = gl_SubgroupInvocationID;
    uint size = gl_SubgroupSize;
    uint carry = 0u;
    uint round = 0u;
    do {
        uint level = round * size + lane;
        uint code = 0u;
        if (level >= 1u && level <= depth) {
            uint bit = depth - level;
            code = (((mc.x >> bit) & 1u) << 2u | ((mc.y >> bit) & 1u) << 1u | ((mc.z >> bit) & 1u)) << (3u * bit);
        }
        uint prefix = carry + subgroupInclusiveAdd(code);   // the path of levels 1..level
        uint key = level <= depth ? ((1u << (3u * level)) | (prefix >> (3u * (depth - level)))) : 0u;
        if (round == 0u) key_stack0 = key;
        if (round == 1u) key_stack1 = key;
        if (round == 2u) key_stack2 = key;
        if (round == 3u) key_stack3 = key;
        carry += subgroupAdd(code);
        ++round;
    } while (round * size <= depth && round < KEY_STACK_ROUNDS);
}

// The stack's key at `level` (dynamically uniform), in every invocation.
uint stack_key(uint level) {
    uint size = gl_SubgroupSize;
    uint round = level / size;
    uint mine = round == 0u ? key_stack0 : round == 1u ? key_stack1 : round == 2u ? key_stack2 : key_stack3;
    return subgroupBroadcast(mine, level % size);
}

// Descends from the root along the key stack to the deepest node at level <=
// target that holds the point. Bounded by the stack's levels; `steps` counts
// the nodes read.
uint descend_key_stack(uint target, inout uint steps) {
    uint node = 0u;
    for (uint level = 0u; level < target && level + 1u < KEY_STACK_LEVELS; ++level) {
        ++steps;
        uint fc = octree_node(node).first_child;
        uint want = stack_key(level + 1u);
        if (fc == NONE) break;
        uint child = fc + (want & 7u);
        if (octree_node(child).key != want) break;   // the node holding the point is missing
        node = child;
    }
    return node;
}

// Section 4.1 with the key stack: from `node` (NONE: from the root, which
// is the descent along the stack), the deepest node at level <= target that
// holds the point (leaf coordinates `mc`). Case 1: a neighbour link towards
// it; case 2: no neighbour at this level, climb to the parent; case 3: the
// node holds it (its key is the stack's) but has children, take the stack's
// next key. Bounded: a walk that has not arrived after 48 steps starts again
// from the root (which arrives within the stack's levels); NONE only if that
// fails too. `steps` counts them.
uint walk_key_stack(uint node, uvec3 mc, uint target, uint depth, inout uint steps) {
    if (node == NONE) node = 0u;
    for (uint it = 0u; it < 64u; ++it) {
        ++steps;
        if (it == 48u) node = 0u;
        OctreeNode n = octree_node(node);
        uint here = stack_key(n.level);
        uint below = stack_key(min(n.level + 1u, depth));
        if (n.key == here) {
            if (n.level >= target || n.first_child == NONE) return node;
            node = n.first_child + (below & 7u);                                   // case 3
            continue;
        }
        ivec3 d = clamp(ivec3(mc >> (depth - n.level)) - key_coords(n.key), ivec3(-1), ivec3(1));
        uint q = octree_neighbour(27u * node + uint((d.x + 1) * 9 + (d.y + 1) * 3 + (d.z + 1)));
        if (q != NONE) { node = q; continue; }                                     // case 1
        if (n.parent == NONE) return NONE;
        node = n.parent;                                                           // case 2
    }
    return NONE;
}

#endif
