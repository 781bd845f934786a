#version 460
// Step 2 (listing 1): spreading. Each particle is referenced by every node of
// its home level that its support overlaps (at most 8): the influence cache.
// Pass `write == 0` counts the references per particle; after a scan of the
// counts, pass `write == 1` writes (node key, particle) pairs at the scanned
// offsets, flagging the reference of the node that contains the particle.
// `source == 1` spreads the level-of-detail particles instead (one per internal
// node, at that node's level). With `ordered`, slot i spreads particle
// order[i]: the original particles in Morton order (pass `write == 2` writes
// their keys), so that every node's list, which the stable sort keeps in
// spreading order, is spatially coherent and its chunks' boxes are tight.
// CPU twin: src/octree/cpu.rs (morton_order, spread).
#include "common.glsl"
layout(local_size_x = 256) in;

layout(std430, set = 0, binding = 0) readonly buffer ParamsBuf { OctreeParams params; };
layout(std430, set = 0, binding = 1) readonly buffer Particles { vec4 pos_h[]; };
layout(std430, set = 0, binding = 2) buffer Counts { uint counts[]; };
layout(std430, set = 0, binding = 3) writeonly buffer Keys { uint keys[]; };
layout(std430, set = 0, binding = 4) writeonly buffer Values { uint values[]; };
layout(std430, set = 0, binding = 5) buffer Counters { uint counters[]; };
layout(std430, set = 0, binding = 6) readonly buffer Internal { uint internal_keys[]; };
layout(std430, set = 0, binding = 7) readonly buffer Order { uint order[]; };

layout(push_constant) uniform Push {
    uint write;
    uint source;          // 0: original particles, 1: LOD particles
    uint capacity;        // entries the key/value buffers hold
    uint count_counter;   // counters[] index of the number of sources
    uint ordered;         // 1: slot i spreads particle order[i]
} pc;

// Morton keys of the particles at this level (30 bits), for their order.
const uint ORDER_LEVEL = 10u;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= counters[pc.count_counter]) return;
    OctreeParams t = params;
    if (pc.write == 2u) {
        keys[i] = shuffled_key(uvec3(node_coords(t, pos_h[i].xyz, ORDER_LEVEL)), ORDER_LEVEL);
        values[i] = i;
        return;
    }
    uint src = pc.ordered != 0u ? order[i] : i;
    vec4 p = pos_h[src];
    uint level = pc.source == 0u ? home_level(t, p.w) : key_level(internal_keys[i]);
    ivec3 lo = node_coords(t, p.xyz - p.w, level);
    ivec3 hi = node_coords(t, p.xyz + p.w, level);
    if (pc.write == 0u) {
        ivec3 n = hi - lo + 1;
        counts[i] = p.w > 0.0 ? uint(n.x * n.y * n.z) : 0u;   // an empty LOD particle spreads nowhere
        return;
    }
    if (!(p.w > 0.0)) return;
    ivec3 home = node_coords(t, p.xyz, level);
    uint slot = counts[i];
    for (int z = lo.z; z <= hi.z; ++z)
    for (int y = lo.y; y <= hi.y; ++y)
    for (int x = lo.x; x <= hi.x; ++x) {
        if (slot < pc.capacity) {
            keys[slot] = prefixed_key(shuffled_key(uvec3(x, y, z), level), level);
            values[slot] = src | (all(equal(ivec3(x, y, z), home)) ? HOME_FLAG : 0u);
        }
        ++slot;
    }
}
