#version 460
// Step 5 (Zhou: augment the unique nodes): every occupied node names all its
// ancestors, one slot per level below max depth; unused slots hold
// INVALID_KEY so they sort last. Sorted and made unique, these are the
// internal nodes A, whose 8 children make up the node array.
// CPU twin: src/octree/cpu.rs (ancestors).
#include "common.glsl"
layout(local_size_x = 256) in;

layout(std430, set = 0, binding = 0) readonly buffer Occupied { uint occupied_keys[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Keys { uint keys[]; };
layout(std430, set = 0, binding = 2) writeonly buffer Values { uint values[]; };
layout(std430, set = 0, binding = 3) readonly buffer Counters { uint counters[]; };

layout(push_constant) uniform Push {
    uint slots;       // ancestor slots per occupied node (the maximum depth)
    uint capacity;
} pc;

void main() {
    uint u = gl_GlobalInvocationID.x;
    if (u >= counters[C_OCCUPIED]) return;
    uint key = occupied_keys[u];
    uint level = key_level(key);
    uint bare = key ^ (1u << (3u * level));
    for (uint t = 0u; t < pc.slots; ++t) {
        uint slot = u * pc.slots + t;
        if (slot >= pc.capacity) break;
        keys[slot] = t < level ? prefixed_key(bare >> (3u * (level - t)), t) : INVALID_KEY;
        values[slot] = u;
    }
}
