#version 460
// The bounds of each chunk of CHUNK consecutive influence entries: the box
// that holds the supports of the particles they reference. The cast tests a
// chunk's box against its slab first and reads the chunk's references only
// where they meet, so a node's long list costs what its part near the slab
// holds (lists are in the order the particles were spread: Morton order).
// Chunks are fixed blocks of the entry array, not of one list, so a chunk at
// a list's end also bounds the next list's first particles (a looser box,
// never a missed one).
// The same pass copies each entry's particle next to it (position and
// support radius, value and volume) where the tree has room for the copies:
// the cast then reads a reference's particle in one fetch, not through its
// index. CPU twins: src/octree/cpu.rs (chunk_bounds, entry_particles).
#include "common.glsl"
layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer Counters { uint counters[]; };
layout(std430, set = 0, binding = 1) readonly buffer Values { uint entry_values[]; };
layout(std430, set = 0, binding = 2) readonly buffer Particles { vec4 pos_h[]; };
layout(std430, set = 0, binding = 3) writeonly buffer Chunks { vec4 chunk_bounds[]; };   // lo.xyz, hi.xyz per chunk
layout(std430, set = 0, binding = 4) readonly buffer ParticleValues { float value[]; };
layout(std430, set = 0, binding = 5) readonly buffer Volumes { float volume[]; };
layout(std430, set = 0, binding = 6) writeonly buffer EntryPosH { vec4 entry_pos_h[]; };
layout(std430, set = 0, binding = 7) writeonly buffer EntryValueCopies { vec2 entry_value[]; };   // value, volume

layout(push_constant) uniform Push {
    uint capacity;   // entries the value buffer holds
    uint copies;     // 1: write each entry's copy of its particle (the tree has room for them)
} pc;

void main() {
    uint chunk = gl_GlobalInvocationID.x;
    uint entries = min(counters[C_ENTRIES], pc.capacity);
    uint first = chunk * CHUNK;
    if (first >= entries) return;
    vec3 lo = vec3(3.0e38), hi = vec3(-3.0e38);
    for (uint e = first; e < min(first + CHUNK, entries); ++e) {
        uint j = entry_values[e] & ~HOME_FLAG;
        vec4 p = pos_h[j];
        if (pc.copies != 0u) {
            entry_pos_h[e] = p;
            entry_value[e] = vec2(value[j], volume[j]);
        }
        lo = min(lo, p.xyz - p.w);
        hi = max(hi, p.xyz + p.w);
    }
    chunk_bounds[2u * chunk] = vec4(lo, 0.0);
    chunk_bounds[2u * chunk + 1u] = vec4(hi, 0.0);
}
