#version 460
// Step 7 (listing 1): level-of-detail particles, bottom-up one level per
// dispatch. Each internal node merges what its 8 children hold: their LOD
// particles and the original particles whose home node they are (after Hong
// et al.): weight m (mass, or h^3 without mass), position and value weighted
// by m, volume summed, support grown to cover the merged supports but capped
// at the node edge so that it still spreads into at most 8 nodes of its level.
// Each also keeps the range (min, max) of the original values in reach of
// it (every particle its leaves' lists hold, home or not): a
// Shepard-normalised sample is a convex combination of the values in its
// reach, so LOD particles move it by at most the range over the originals
// they stand for and those in reach (the bound an error tolerance reads,
// over every LOD particle a slab reads).
// And its node's fill: the share of its volume in nodes home to particles
// (such a node counts whole; one only reached by its neighbours' supports,
// outside the free surface, not), recursively.
// A node cut by the free surface has a fill below 1, and its one LOD
// particle, which spreads over the whole node, grows the silhouette there.
// CPU twin: src/octree/cpu.rs (lod_merge).
#include "common.glsl"
layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer ParamsBuf { OctreeParams params; };
layout(std430, set = 0, binding = 1) readonly buffer Nodes { OctreeNode nodes[]; };
layout(std430, set = 0, binding = 2) readonly buffer InternalNode { uint internal_node[]; };
layout(std430, set = 0, binding = 3) readonly buffer EntryValues { uint entry_values[]; };
layout(std430, set = 0, binding = 4) readonly buffer Particles { vec4 pos_h[]; };
layout(std430, set = 0, binding = 5) readonly buffer Values { float value[]; };
layout(std430, set = 0, binding = 6) readonly buffer Masses { float mass[]; };
layout(std430, set = 0, binding = 7) readonly buffer Volumes { float volume[]; };
layout(std430, set = 0, binding = 8) buffer LodParticles { vec4 lod_pos_h[]; };
layout(std430, set = 0, binding = 9) buffer LodValues { float lod_value[]; };
layout(std430, set = 0, binding = 10) buffer LodMasses { float lod_mass[]; };
layout(std430, set = 0, binding = 11) buffer LodVolumes { float lod_volume[]; };
layout(std430, set = 0, binding = 12) readonly buffer Counters { uint counters[]; };
// How many original particles each LOD particle stands for: its kernel weight
// counts that many times, so the weight sums (and the edge fade) keep the
// magnitude of the particles it replaces.
layout(std430, set = 0, binding = 13) buffer LodCounts { float lod_count[]; };
layout(std430, set = 0, binding = 14) buffer LodRanges { vec2 lod_range[]; };
layout(std430, set = 0, binding = 15) buffer LodFills { vec2 lod_fill[]; };   // x: fill (y: near fill, octree/lod_near.comp)

layout(push_constant) uniform Push {
    uint level;
} pc;

void main() {
    uint r = counters[C_LEVEL_BEGIN + pc.level] + gl_GlobalInvocationID.x;
    if (r >= counters[C_LEVEL_BEGIN + pc.level + 1u] || r >= counters[C_INTERNAL]) return;
    uint first_child = nodes[internal_node[r]].first_child;
    float w_sum = 0.0, wq_sum = 0.0, v_sum = 0.0, n_sum = 0.0;
    vec3 wp_sum = vec3(0.0);
    vec2 range = vec2(uintBitsToFloat(0x7f800000u), uintBitsToFloat(0xff800000u));   // (min, max) of the original values: +inf, -inf
    float fill = 0.0;
    // Pass 1: weighted sums.
    for (uint c = 0u; c < 8u; ++c) {
        OctreeNode child = nodes[first_child + c];
        bool has_home = false;
        if (child.first_child != NONE) {
            uint rc = (child.first_child - 1u) / 8u;
            float w = lod_mass[rc];
            w_sum += w; wp_sum += w * lod_pos_h[rc].xyz; wq_sum += w * lod_value[rc]; v_sum += lod_volume[rc]; n_sum += lod_count[rc];
            vec2 rr = lod_range[rc];
            if (rr.x <= rr.y) range = vec2(min(range.x, rr.x), max(range.y, rr.y));
        }
        for (uint e = child.own_start; e < child.own_start + child.own_count; ++e) {
            uint v = entry_values[e];
            uint i = v & ~HOME_FLAG;
            // Every value in reach of the node counts towards its range; only
            // its home particles merge.
            range = vec2(min(range.x, value[i]), max(range.y, value[i]));
            if ((v & HOME_FLAG) == 0u) continue;
            has_home = true;
            float w = mass[i];
            w_sum += w; wp_sum += w * pos_h[i].xyz; wq_sum += w * value[i]; v_sum += volume[i]; n_sum += 1.0;
        }
        // (A child home to particles counts whole: a particle that lives at
        // an internal node's level spans it.)
        fill += has_home ? 1.0 : child.first_child != NONE ? lod_fill[(child.first_child - 1u) / 8u].x : 0.0;
    }
    lod_fill[r] = vec2(fill * 0.125);
    if (!(w_sum > 0.0)) {   // only spilled-over supports below: no LOD particle
        lod_pos_h[r] = vec4(0.0);
        lod_value[r] = 0.0; lod_mass[r] = 0.0; lod_volume[r] = 0.0; lod_count[r] = 0.0;
        lod_range[r] = range;
        return;
    }
    vec3 centre = wp_sum / w_sum;
    // Pass 2: the support that covers every merged support, capped at the node edge.
    float reach = 0.0;
    for (uint c = 0u; c < 8u; ++c) {
        OctreeNode child = nodes[first_child + c];
        if (child.first_child != NONE) {
            vec4 q = lod_pos_h[(child.first_child - 1u) / 8u];
            if (q.w > 0.0) reach = max(reach, distance(q.xyz, centre) + q.w);
        }
        for (uint e = child.own_start; e < child.own_start + child.own_count; ++e) {
            uint v = entry_values[e];
            if ((v & HOME_FLAG) == 0u) continue;
            vec4 q = pos_h[v & ~HOME_FLAG];
            reach = max(reach, distance(q.xyz, centre) + q.w);
        }
    }
    lod_pos_h[r] = vec4(centre, min(reach, level_edge(params, pc.level)));
    lod_value[r] = wq_sum / w_sum;
    lod_mass[r] = w_sum;
    lod_volume[r] = v_sum;
    lod_count[r] = n_sum;
    lod_range[r] = range;
}
