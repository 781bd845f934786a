// Shared by the octree stages: shuffled xyz keys (appendix A, eq. 2), home
// levels, node coordinates and the counters block. CPU twin: src/octree/cpu.rs.
#ifndef TOPOCAST_OCTREE_COMMON_GLSL
#define TOPOCAST_OCTREE_COMMON_GLSL
#include "shared/types.glsl"

const uint NONE = 0xFFFFFFFFu;
const uint INVALID_KEY = 0xFFFFFFFFu;
const uint HOME_FLAG = 0x80000000u;
// Influence entries per chunk of chunk_bounds.comp (src/octree/mod.rs: CHUNK).
const uint CHUNK = 8u;

// Indices into the counters buffer (src/octree/mod.rs mirrors them).
const uint C_PARTICLES = 0u;
const uint C_ENTRIES = 1u;
const uint C_OCCUPIED = 2u;
const uint C_ANCESTOR_SLOTS = 3u;
const uint C_INTERNAL = 4u;
const uint C_NODES = 5u;
const uint C_LOD_ENTRIES = 6u;
const uint C_LOD_OCCUPIED = 7u;
const uint C_OVERFLOW = 8u;
const uint C_LEVEL_BEGIN = 16u;   // 16 + l: rank in A of the first internal node of level l (l = 0..15)
const uint C_RAW = 32u;           // 32 + c: the unclamped value of counter c

// Overflow bits: which capacity a build exceeded.
const uint OVERFLOW_ENTRIES = 1u;
const uint OVERFLOW_OCCUPIED = 2u;
const uint OVERFLOW_ANCESTORS = 4u;
const uint OVERFLOW_NODES = 8u;
const uint OVERFLOW_LOD_ENTRIES = 16u;
const uint OVERFLOW_DEPTH = 32u;

// Node edge at `level` and its inverse, exact powers-of-two scalings of L.
float level_edge(OctreeParams t, uint level) { return ldexp(t.origin_edge.w, -int(level)); }
float level_inv_edge(OctreeParams t, uint level) { return ldexp(t.inv_edge.x, int(level)); }

// The deepest level <= D whose node edge is at least the support's diameter
// 2h: the support then overlaps at most 2 nodes per axis there (8 in all).
// (An edge of only h would let a support straddle 3 nodes per axis.)
uint home_level(OctreeParams t, float h) {
    uint level = t.depth.x;
    while (level > 0u && level_edge(t, level) < 2.0 * h) --level;
    return level;
}

// Node coordinate along each axis of the point x at `level`, clamped into the cube.
ivec3 node_coords(OctreeParams t, vec3 x, uint level) {
    float s = level_inv_edge(t, level);
    ivec3 c = ivec3(floor((x - t.origin_edge.xyz) * s));
    return clamp(c, ivec3(0), ivec3((1 << level) - 1));
}

// Eq. (2): x1y1z1 x2y2z2 ... with the root's child bits highest.
uint shuffled_key(uvec3 c, uint level) {
    uint key = 0u;
    for (uint b = 0u; b < level; ++b) {
        key |= ((c.x >> b) & 1u) << (3u * b + 2u);
        key |= ((c.y >> b) & 1u) << (3u * b + 1u);
        key |= ((c.z >> b) & 1u) << (3u * b);
    }
    return key;
}

uint prefixed_key(uint key, uint level) { return (1u << (3u * level)) | key; }

uint key_level(uint prefixed) { return uint(findMSB(prefixed)) / 3u; }

// Zhou's lookup tables, by formula. Child c of a parent has position bits
// (x, y, z) = (c >> 2, c >> 1, c) & 1; neighbour direction j in 0..27 is
// (dx, dy, dz) = (j / 9, j / 3 % 3, j % 3) - 1. The neighbour lies in the
// parent's neighbour lut_parent(c, j) and is that node's child lut_child(c, j).
ivec3 neighbour_direction(uint j) { return ivec3(int(j / 9u), int((j / 3u) % 3u), int(j % 3u)) - 1; }
ivec3 child_bits(uint c) { return ivec3(int((c >> 2u) & 1u), int((c >> 1u) & 1u), int(c & 1u)); }
uint lut_parent(uint c, uint j) {
    ivec3 u = child_bits(c) + neighbour_direction(j);   // in -1..2
    ivec3 p = u >> 1;                                    // arithmetic shift: floor(u / 2)
    return uint((p.x + 1) * 9 + (p.y + 1) * 3 + (p.z + 1));
}
uint lut_child(uint c, uint j) {
    ivec3 u = (child_bits(c) + neighbour_direction(j)) & 1;
    return uint(u.x * 4 + u.y * 2 + u.z);
}

// First index in sorted `keys[0, n)` whose key is >= `key` (bounded: 32 steps).
#define DEFINE_LOWER_BOUND(NAME, ARRAY) \
uint NAME(uint key, uint n) { \
    uint lo = 0u, hi = n; \
    for (uint it = 0u; it < 32u && lo < hi; ++it) { \
        uint mid = (lo + hi) >> 1u; \
        if (ARRAY[mid] < key) lo = mid + 1u; else hi = mid; \
    } \
    return lo; \
}

#endif
