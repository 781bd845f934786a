#version 460
// The topology-cached raycaster (sections 3-6). One workgroup per packet of
// SLAB_EDGE x SLAB_EDGE rays; each step of the main loop reconstructs one slab
// of SLICES samples per ray, all rays at the same sample indices k.
//  - Node cache (section 4): the slab's mid-point gives the node of interest,
//    reached from the previous slab's node by the stackless walk of section 4.1
//    (neighbour link, climb to the parent when there is none, descend with
//    the shuffled-key stack of appendix A); the nodes holding the slab's 8
//    corners are found from it the same way and cached in shared memory for
//    all rays, with the ancestors that hold references of larger particles.
//  - Influence cache (section 5): a cached node's references are every
//    particle whose support overlaps it, so a sample needs no neighbour node.
//  - Slab cache (section 6): each particle read contributes to every sample of
//    the slab that lies in its node; the weighted sums (numerator and
//    denominator of eq. 1) of all samples sit in shared memory, where the
//    compositing (and the gradients of iso and mixed modes) read them.
//  - LOD (section 4.3): the slab's footprint picks the level whose node edge
//    matches it; there the merged particles replace the finer ones.
//  - Empty-space skipping and early ray termination for the whole packet.
// Each switch (specialization constants 4-7) removes exactly one mechanism.
// CPU twin of the image: src/render/reference.rs (the same model, exact).
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_vote : require
#extension GL_KHR_shader_subgroup_ballot : require
#extension GL_KHR_shader_subgroup_shuffle : require
#include "octree/common.glsl"
#include "shared/kernels.glsl"

layout(constant_id = 0) const uint SLAB_EDGE = 8u;
layout(constant_id = 1) const uint SLICES = 3u;
layout(constant_id = 2) const uint NODE_CACHE_SLOTS = 16u;
// The switches of Table 1 and the render mode, as specialization constants:
// each variant holds only its own code.
layout(constant_id = 4) const bool NODE_CACHE = true;
layout(constant_id = 5) const bool INFLUENCE_CACHE = true;
layout(constant_id = 6) const bool SLAB_CACHE = true;
layout(constant_id = 7) const bool LEVEL_OF_DETAIL = true;
layout(constant_id = 8) const uint MODE = 0u;   // 0 dvr, 1 iso, 2 mixed
// A 1-D workgroup of SLAB_EDGE^2 invocations (ray i is pixel (i % edge, i / edge)
// of the packet): lavapipe numbers subgroups reliably only in 1-D workgroups.
layout(local_size_x_id = 3) in;   // the host sets it to SLAB_EDGE * SLAB_EDGE

const uint RAYS = SLAB_EDGE * SLAB_EDGE;

layout(std430, set = 0, binding = 0) readonly buffer ParamsBuf { OctreeParams tree; };
layout(std430, set = 0, binding = 1) readonly buffer Nodes { OctreeNode nodes[]; };
layout(std430, set = 0, binding = 2) readonly buffer Neighbours { uint neighbours[]; };
layout(std430, set = 0, binding = 3) readonly buffer EntryValues { uint entry_values[]; };
layout(std430, set = 0, binding = 4) readonly buffer Particles { vec4 pos_h[]; };
layout(std430, set = 0, binding = 5) readonly buffer Values { float value[]; };
layout(std430, set = 0, binding = 6) readonly buffer Volumes { float volume[]; };
layout(std430, set = 0, binding = 7) readonly buffer LodEntryValues { uint lod_entry_values[]; };
layout(std430, set = 0, binding = 8) readonly buffer LodParticles { vec4 lod_pos_h[]; };
layout(std430, set = 0, binding = 9) readonly buffer LodValues { float lod_value[]; };
layout(std430, set = 0, binding = 10) readonly buffer LodVolumes { float lod_volume[]; };
layout(std430, set = 0, binding = 11) readonly buffer BoundsBuf { Bounds bounds; };
layout(std430, set = 0, binding = 12) readonly buffer RenderBuf { RenderParams params; };
layout(std430, set = 0, binding = 13) readonly buffer TransferTable { vec4 tf_table[]; };
layout(std430, set = 0, binding = 14) buffer Image { vec4 image[]; };   // also the accumulator between passes
layout(std430, set = 0, binding = 15) buffer FlagsBuf { Flags flags; };
layout(std430, set = 0, binding = 16) readonly buffer TcBuf { TcParams tc; };
layout(std430, set = 0, binding = 17) readonly buffer Counters { uint counters[]; };
// Resumable traversal: lavapipe ends every loop of a shader once their
// iterations together reach 65535 per SIMD batch, so a packet stops at a slab
// boundary when its work budget is spent, saves where it is, and the next
// pass (another dispatch) resumes it. x: next k, y: node of interest, z: 1 while unfinished.
layout(std430, set = 0, binding = 18) buffer PacketState { uvec4 packet_state[]; };
// Per pass: (packets left unfinished, 1, 1, 0), the next pass's indirect dispatch.
layout(std430, set = 0, binding = 19) buffer Unfinished { uvec4 unfinished[]; };
layout(std430, set = 0, binding = 20) readonly buffer LodCounts { float lod_count[]; };   // multiplicity of a LOD particle's weight
// Two lists of unfinished packets: pass p appends to list p % 2, and pass p + 1 runs that list.
layout(std430, set = 0, binding = 21) buffer ActivePackets { uint active_packets[]; };
// Iso and mixed modes: per ray, the previous sample's value and whether it was covered.
layout(std430, set = 0, binding = 22) buffer RayState { vec2 ray_state[]; };

layout(push_constant) uniform Push {
    uint pass;      // 0: first pass (initialises the packet), > 0: resume
    uint budget;    // loop iterations a pass may spend (below lavapipe's 65535)
    uint packets_x; // packets per image row
} pc;

#include "shared/ray.glsl"

// ---- shared memory: the slab cache, the node cache, the key stack ---------
// Particles fetched for the current slab (see the slab-cache gather below).
// Each round every invocation examines FETCH_PER_LANE references; a subgroup
// compacts what it keeps into its own region, so a round needs no barrier
// until its particles are read (two barriers per RAYS * FETCH_PER_LANE references).
const uint FETCH_PER_LANE = 4u;                       // references per invocation and fetch round
const uint REGION_PER_LANE = 12u;                     // a subgroup's region: this many entries per invocation
const uint FETCH_CAPACITY = REGION_PER_LANE * RAYS;
// The slab cache's particles serve up to EPOCH_SLABS slabs: they are fetched
// for the box of the next EPOCH_SLABS (or, where that box is too large for
// the node cache, EPOCH_SLABS / 2) slabs' samples and kept while the packet's
// slabs stay inside it (each slab still takes only its own samples).
const uint EPOCH_SLABS = 4u;
shared vec4 fetched_pos_h[FETCH_CAPACITY];
shared float fetched_value[FETCH_CAPACITY];    // numerator factor (m q, or V q)
shared float fetched_weight[FETCH_CAPACITY];   // denominator factor m
shared uint fetched_index[FETCH_CAPACITY];    // the particle (or LOD particle) index
shared uint fetched_count[64];            // per subgroup
// The cached lists as the slab cache reads them: slot c's own references are
// numbers cache_own_start[c] .. cache_own_start[c + 1] of all slots' own lists
// together, starting at entry cache_own_first[c]; likewise for the LOD lists.
shared uint cache_own_start[NODE_CACHE_SLOTS + 1u];
shared uint cache_lod_start[NODE_CACHE_SLOTS + 1u];
shared uint cache_own_first[NODE_CACHE_SLOTS];
shared uint cache_lod_first[NODE_CACHE_SLOTS];
shared float slab_num[SLICES * RAYS];     // sum q_i W (or V_i q_i W) per slab sample
shared float slab_den[SLICES * RAYS];     // sum W per slab sample
shared uint cache_node[NODE_CACHE_SLOTS]; // node index of each cached node
shared uint cache_use_lod[NODE_CACHE_SLOTS];
shared ivec4 cache_key[NODE_CACHE_SLOTS];      // node coordinates (xyz) and level (w) of each cached node
shared ivec4 cache_box_lo[NODE_CACHE_SLOTS];   // node coordinates of the fetch box's low corner at each slot's level
shared uint cache_count;
shared uint cache_overflow;
shared uint key_stack[16];                // shuffled key of the node holding the mid-point, per level
shared uint interest_node;                // the current node of interest
// What each subgroup publishes for the next slab, double-buffered by slab
// parity (a subgroup may publish slab i + 1 before another has read slab i).
shared vec3 box_lo[64];
shared vec3 box_hi[64];
shared vec3 epoch_box_lo[64];   // per subgroup: the box of the next EPOCH_SLABS slabs' samples
shared vec3 epoch_box_hi[64];
shared vec3 half_epoch_box_lo[64];
shared vec3 half_epoch_box_hi[64];
shared uint publish_stop[64];
shared uint publish_cost[64];
// Integers are exchanged through integer arrays: small integers punned into
// floats are denormals, which drivers may flush to zero.
shared uint xchg_a[32];
shared uint xchg_b[32];

ivec3 key_coords(uint prefixed) {
    uint level = key_level(prefixed);
    uint key = prefixed ^ (1u << (3u * level));
    ivec3 c = ivec3(0);
    for (uint b = 0u; b < level; ++b) {
        c.x |= int((key >> (3u * b + 2u)) & 1u) << b;
        c.y |= int((key >> (3u * b + 1u)) & 1u) << b;
        c.z |= int((key >> (3u * b)) & 1u) << b;
    }
    return c;
}

bool node_holds(uint node, vec3 x) {
    OctreeNode n = nodes[node];
    return all(equal(node_coords(tree, x, n.level), key_coords(n.key)));
}

// Section 4.1: from `node`, the deepest node at level <= target that holds y.
// Case 1: a neighbour link leads towards y; case 2: no neighbour at this level,
// climb to the parent; case 3: the node holds y but has children, descend.
// Bounded; returns NONE when the bound is hit (the caller restarts from the root).
uint walk(uint node, vec3 y, uint target) {
    for (uint it = 0u; it < 64u; ++it) {
        OctreeNode n = nodes[node];
        ivec3 c = node_coords(tree, y, n.level);
        ivec3 own = key_coords(n.key);
        if (all(equal(c, own))) {
            if (n.level >= target || n.first_child == NONE) return node;
            ivec3 b = node_coords(tree, y, n.level + 1u) & 1;            // case 3
            node = n.first_child + uint(b.x * 4 + b.y * 2 + b.z);
            continue;
        }
        ivec3 d = clamp(c - own, ivec3(-1), ivec3(1));
        uint q = neighbours[27u * node + uint((d.x + 1) * 9 + (d.y + 1) * 3 + (d.z + 1))];
        if (q != NONE) { node = q; continue; }                            // case 1
        if (n.parent == NONE) return NONE;
        node = n.parent;                                                  // case 2
    }
    return NONE;
}

// Descends from the root along the shuffled-key stack (appendix A).
uint descend_key_stack(uint target) {
    uint node = 0u;
    for (uint level = 0u; level < target && level < 15u; ++level) {
        uint fc = nodes[node].first_child;
        if (fc == NONE) break;
        node = fc + (key_stack[level + 1u] & 7u);
    }
    return node;
}

// Adds `node` to the cache unless present; called by one thread at a time.
shared uint fill_cost;   // loop iterations invocation 0 spent filling the cache (for the pass budget)

void cache_insert(uint node, uint use_lod) {
    fill_cost += cache_count + 1u;
    for (uint s = 0u; s < cache_count; ++s) if (cache_node[s] == node) return;
    if (cache_count >= NODE_CACHE_SLOTS) { cache_overflow = 1u; return; }
    cache_node[cache_count] = node;
    cache_use_lod[cache_count] = use_lod;
    cache_count += 1u;
}

// Adds the references of one list to the samples of `mask` (bit s: slice s).
// `cull_lo`/`cull_hi` bound the samples this call serves (the subgroup's, so the
// test is the same for adjacent rays and skips a particle for all of them at once).
vec3 cull_lo, cull_hi;

void gather_list(uint start, uint count, bool lod, bool home_only, vec3 origin, vec3 dir, float step, uint k,
                 uint mask, uint kernel, uint interpolant, inout float num[SLICES], inout float den[SLICES]) {
    for (uint e = start; e < start + count; ++e) {
        uint v = lod ? lod_entry_values[e] : entry_values[e];
        if (home_only && (v & HOME_FLAG) == 0u) continue;
        uint j = v & ~HOME_FLAG;
        vec4 p = lod ? lod_pos_h[j] : pos_h[j];
        if (any(lessThan(p.xyz + p.w, cull_lo)) || any(greaterThan(p.xyz - p.w, cull_hi))) continue;
        float q = lod ? lod_value[j] : value[j];
        float m = lod ? lod_count[j] : 1.0;
        // Shepard: sum m q W / sum m W; SPH: sum V q W (V of a LOD particle is already a sum).
        q = interpolant == 1u ? q * (lod ? lod_volume[j] : volume[j]) : q * m;
        float h2 = p.w * p.w;
        for (uint s = 0u; s < SLICES; ++s) {
            if ((mask & (1u << s)) == 0u) continue;
            vec3 x = origin + (float(k + s) * step) * dir;
            vec3 d = x - p.xyz;
            float d2 = dot(d, d);
            if (d2 < h2) {
                float w = kernel_weight(kernel, d2, p.w);
                num[s] += q * w;
                den[s] += m * w;
            }
        }
    }
}

// Whether a sample at x uses the lists of `node` (with or without the influence
// cache: without it, a node's own particles reach the samples of its 27-neighbourhood).
bool sample_uses(uint node, vec3 x, bool influence_cache) {
    OctreeNode n = nodes[node];
    ivec3 d = node_coords(tree, x, n.level) - key_coords(n.key);
    return influence_cache ? all(equal(d, ivec3(0))) : all(lessThanEqual(abs(d), ivec3(1)));
}

// The subgroup's box of its rays' samples a..b (none where !live or a > b):
// a straight segment is bounded by its two ends.
void segment_box(bool live, int a, int b, vec3 origin, vec3 dir, float step, out vec3 lo, out vec3 hi) {
    vec3 l = vec3(3.0e38), h = vec3(-3.0e38);
    if (live && a <= b) {
        vec3 xa = origin + (float(a) * step) * dir, xb = origin + (float(b) * step) * dir;
        l = min(xa, xb); h = max(xa, xb);
    }
    lo = subgroupMin(l); hi = subgroupMax(h);
}

// The samples of one ray in the slab at k that lie on its segment [k0, k1]:
// whether there are any, and their box; cull_lo/cull_hi get the subgroup's box.
void slab_box(uint k, int k0, int k1, bool done, vec3 origin, vec3 dir, float step,
              out bool ray_live, out vec3 lane_lo, out vec3 lane_hi, out vec3 epoch_lo, out vec3 epoch_hi,
              out vec3 half_lo, out vec3 half_hi) {
    ray_live = !done && int(k + SLICES) > k0 && int(k) <= k1;
    vec3 lo = vec3(3.0e38), hi = vec3(-3.0e38);
    for (uint s = 0u; s < SLICES; ++s) {
        if (!ray_live || int(k + s) < k0 || int(k + s) > k1) continue;
        vec3 x = origin + (float(k + s) * step) * dir;
        lo = min(lo, x); hi = max(hi, x);
    }
    lane_lo = lo; lane_hi = hi;
    cull_lo = subgroupMin(lo); cull_hi = subgroupMax(hi);
    int a = max(int(k), k0);
    segment_box(!done, a, min(int(k + EPOCH_SLABS * SLICES) - 1, k1), origin, dir, step, epoch_lo, epoch_hi);
    segment_box(!done, a, min(int(k + EPOCH_SLABS / 2u * SLICES) - 1, k1), origin, dir, step, half_lo, half_hi);
}

// Longest side of the box [lo, hi] (0 for an empty box).
float box_size(vec3 lo, vec3 hi) {
    vec3 e = max(hi - lo, vec3(0.0));
    return max(e.x, max(e.y, e.z));
}

// What each subgroup publishes for a slab (at: slab parity 0 or 1): its
// samples' boxes, whether every ray of it that writes a pixel is done, and
// the loop cost of the slab before.
void publish_slab(uint at, vec3 epoch_lo, vec3 epoch_hi, vec3 half_lo, vec3 half_hi, bool stop, uint cost) {
    if (subgroupElect()) {
        uint i = at * 32u + gl_SubgroupID;
        box_lo[i] = cull_lo; box_hi[i] = cull_hi;
        epoch_box_lo[i] = epoch_lo; epoch_box_hi[i] = epoch_hi;
        half_epoch_box_lo[i] = half_lo; half_epoch_box_hi[i] = half_hi;
        publish_stop[i] = stop ? 1u : 0u; publish_cost[i] = cost;
    }
}

// The field at slab sample (slice s, ray) from the slab cache; `own` where it has no support.
float slab_value(uint s, uint ray, uint interpolant, float own) {
    float d = slab_den[s * RAYS + ray];
    return d > 0.0 ? (interpolant == 1u ? slab_num[s * RAYS + ray] : slab_num[s * RAYS + ray] / d) : own;
}

// The slab cache's per-slab inputs.
struct SlabGather {
    uint kernel;
    uint interpolant;
    vec3 lo;            // the packet's box of live samples
    vec3 hi;
    bool influence;     // false: only home references count (the 27-neighbourhood is cached)
};

// One fetch round: each invocation examines FETCH_PER_LANE references of the
// cached lists (own lists, or LOD lists when `lod`), and its subgroup keeps,
// in its own region of shared memory and in reference order, the particles
// whose support meets the slab and that no earlier cached node of their level
// references too. Returns the loop iterations spent (for the pass budget).
uint slab_fetch_round(const bool lod, uint base, uint total, inout uint slot, SlabGather g, inout uint fill) {
    uint lid = gl_LocalInvocationIndex;
    uint region = gl_SubgroupID * REGION_PER_LANE * gl_SubgroupSize;
    uint fill_start = fill;
    uint cost = FETCH_PER_LANE;
    for (uint i = 0u; i < FETCH_PER_LANE; ++i) {
        uint t = base + i * RAYS + lid;
        bool keep = false;
        vec4 pp = vec4(0.0);
        uint j = 0u;
        uint walked = 0u;   // this lane's loop trips; the batch spends the subgroup's longest
        if (t < total) {
            // This lane's references only increase, so its slot cursor only advances.
            while (slot + 1u < cache_count && (lod ? cache_lod_start[slot + 1u] : cache_own_start[slot + 1u]) <= t) { ++slot; ++walked; }
            uint e = t - (lod ? cache_lod_start[slot] : cache_own_start[slot]);
            uint v = lod ? lod_entry_values[cache_lod_first[slot] + e] : entry_values[cache_own_first[slot] + e];
            j = v & ~HOME_FLAG;
            pp = lod ? lod_pos_h[j] : pos_h[j];
            keep = (g.influence || (v & HOME_FLAG) != 0u) && pp.w > 0.0 && support_meets_box(pp, g.lo, g.hi);
            if (g.influence) {
                ivec4 kc = cache_key[slot];
                ivec3 r_lo = node_coords(tree, pp.xyz - pp.w, uint(kc.w));
                if (!lod) {
                    // Every node of its level that references it (the spread rule of
                    // the build) is a tree node, and those that meet the box are
                    // cached: it is kept from the first, the lowest coordinates of
                    // both ranges.
                    keep = keep && all(equal(kc.xyz, max(r_lo, cache_box_lo[slot].xyz)));
                } else {
                    // A LOD particle may also reference keys that are no tree node
                    // (they are spread after the nodes exist): keep it from the first
                    // cached node of its level whose LOD list holds it.
                    ivec3 r_hi = node_coords(tree, pp.xyz + pp.w, uint(kc.w));
                    for (uint c = 0u; c < slot; ++c) {
                        ivec4 kp = cache_key[c];
                        if (kp.w == kc.w && cache_use_lod[c] != 0u && all(greaterThanEqual(kp.xyz, r_lo)) && all(lessThanEqual(kp.xyz, r_hi))) keep = false;
                    }
                    walked += slot;
                }
            }
        }
        cost += subgroupMax(walked);
        uvec4 kept = subgroupBallot(keep);
        uvec4 below = kept & gl_SubgroupLtMask;
        uint rank = bitCount(below.x) + bitCount(below.y) + bitCount(below.z) + bitCount(below.w);
        if (keep) {
            fetched_pos_h[region + fill + rank] = pp;
            fetched_index[region + fill + rank] = j;
        }
        fill += bitCount(kept.x) + bitCount(kept.y) + bitCount(kept.z) + bitCount(kept.w);
    }
    subgroupMemoryBarrierShared();
    subgroupBarrier();
    // Only the kept particles' values are read.
    for (uint c = fill_start + gl_SubgroupInvocationID; c < fill; c += gl_SubgroupSize) {
        uint j = fetched_index[region + c];
        float q = lod ? lod_value[j] : value[j];
        float m = lod ? lod_count[j] : 1.0;   // a LOD particle's weight counts its multiplicity
        // Shepard: sum m q W / sum m W; SPH: sum V q W (V of a LOD particle is already a sum).
        fetched_value[region + c] = g.interpolant == 1u ? q * (lod ? lod_volume[j] : volume[j]) : q * m;
        fetched_weight[region + c] = m;
    }
    cost += (fill - fill_start + gl_SubgroupSize - 1u) / gl_SubgroupSize;
    if (subgroupElect()) fetched_count[gl_SubgroupID] = fill;
    return cost;
}

// Adds the particles of the last fetch round to this ray's slab samples: the
// subgroup takes, by ballot, the kept particles that meet its own box
// (cull_lo/cull_hi), so its loop runs once per such particle. Returns the loop
// iterations spent.
uint slab_accumulate(vec3 xs[SLICES], uint live_mask, SlabGather g, inout float num[SLICES], inout float den[SLICES]) {
    uint region_size = REGION_PER_LANE * gl_SubgroupSize;
    uint kept = 0u;
    for (uint r = 0u; r < gl_NumSubgroups; ++r) kept += fetched_count[r];
    uint cost = gl_NumSubgroups;
    // The regions read as one list: element e lies in region r at e - (counts before r).
    uint r = 0u, before = 0u;
    for (uint base = 0u; base < kept; base += gl_SubgroupSize) {
        ++cost;
        uint e = base + gl_SubgroupInvocationID;
        bool hit = false;
        uint index = 0u;
        if (e < kept) {
            while (r + 1u < gl_NumSubgroups && before + fetched_count[r] <= e) { before += fetched_count[r]; ++r; }
            index = r * region_size + (e - before);
            vec4 q4 = fetched_pos_h[index];
            hit = support_meets_box(q4, cull_lo, cull_hi);
        }
        cost += 1u;
        uvec4 ballot = subgroupBallot(hit);
        for (uint w = 0u; w < 4u && 32u * w < gl_SubgroupSize; ++w) {
            uint bits = ballot[w];
            for (uint guard = 0u; bits != 0u && guard < 32u; ++guard) {
                uint i = subgroupShuffle(index, 32u * w + uint(findLSB(bits)));
                bits &= bits - 1u;
                ++cost;
                vec4 q4 = fetched_pos_h[i];
                // One particle, all of this ray's samples: 1/h and 1/h^3 once,
                // and no branch (a masked branch saves nothing on CPU drivers).
                float inv_h = 1.0 / q4.w;
                float inv_h3 = inv_h * inv_h * inv_h;
                float fq = fetched_value[i];
                float fm = fetched_weight[i];
                for (uint s = 0u; s < SLICES; ++s) {
                    vec3 d = xs[s] - q4.xyz;
                    float q = sqrt(dot(d, d)) * inv_h;
                    float wk = ((live_mask >> s) & 1u) != 0u ? kernel_weight_q(g.kernel, q, inv_h3) : 0.0;
                    num[s] += fq * wk;
                    den[s] += fm * wk;
                }
            }
        }
    }
    return cost;
}

// Before a fetch round: when a region might overflow in it, adds what is
// kept to this slab's samples now and empties the regions (the epoch then
// serves this slab only). Uniform: every subgroup reads the same counts.
uint slab_flush_if_full(vec3 xs[SLICES], uint live_mask, SlabGather g, inout float num[SLICES], inout float den[SLICES],
                        inout uint fill, inout bool flushed) {
    uint most = 0u;
    for (uint r = 0u; r < gl_NumSubgroups; ++r) most = max(most, fetched_count[r]);
    uint cost = gl_NumSubgroups;
    if (most + FETCH_PER_LANE * gl_SubgroupSize > REGION_PER_LANE * gl_SubgroupSize) {
        cost += slab_accumulate(xs, live_mask, g, num, den);
        flushed = true;
        fill = 0u;
        barrier();
    }
    return cost;
}

void main() {
    RenderParams p = params;
    TcParams cfg = tc;
    const bool use_node_cache = NODE_CACHE;
    const bool use_influence = INFLUENCE_CACHE;
    const bool use_slab_cache = SLAB_CACHE;
    const bool use_lod = LEVEL_OF_DETAIL;
    const uint mode = MODE;
    uint stride = cfg.mode.y;
    uint border = (SLAB_EDGE - stride) / 2u;
    uint lid = gl_LocalInvocationIndex;
    uvec2 local = uvec2(lid % SLAB_EDGE, lid / SLAB_EDGE);
    // Pass 0 runs every packet (a 2-D grid of workgroups); pass p > 0 the
    // packets that pass p - 1 left unfinished, one workgroup each.
    uint packet_count = pc.packets_x * ((p.image.y + stride - 1u) / stride);
    uint packet = pc.pass == 0u ? gl_WorkGroupID.y * pc.packets_x + gl_WorkGroupID.x
                                : active_packets[((pc.pass - 1u) & 1u) * packet_count + gl_WorkGroupID.x];
    uvec2 packet_xy = uvec2(packet % pc.packets_x, packet / pc.packets_x);
    ivec2 pixel_i = ivec2(packet_xy * stride + local) - int(border);
    bool in_image = pixel_i.x >= 0 && pixel_i.y >= 0 && pixel_i.x < int(p.image.x) && pixel_i.y < int(p.image.y);
    bool writes = in_image && local.x >= border && local.y >= border && local.x < border + stride && local.y < border + stride;
    uvec2 pixel = uvec2(clamp(pixel_i, ivec2(0), ivec2(p.image.xy) - 1));
    uint depth = tree.depth.x;
    uint kernel = p.image.z;
    uint interpolant = p.image.w;
    float step = p.up.w;

    vec3 origin = p.eye.xyz;
    vec3 dir = camera_ray(p, pixel);
    Bounds b = bounds;
    float t_enter, t_exit;
    bool hits = in_image && b.count.x > 0u && ray_box(origin, dir, b.lo.xyz, b.hi.xyz, t_enter, t_exit);
    int k0 = hits ? int(ceil(t_enter / step)) : 0x7fffffff;
    int k1 = hits ? int(floor(t_exit / step)) : -1;
    if (hits && k1 - k0 + 1 > int(p.limits.x)) {
        atomicAdd(flags.ray_steps_exceeded, 1u);
        k1 = k0 + int(p.limits.x) - 1;
    }
    uvec4 state = pc.pass == 0u ? uvec4(0u, NONE, 1u, 0u) : packet_state[packet];
    if (state.z == 0u) return;   // this packet finished in an earlier pass (uniform)
    vec4 acc = (pc.pass == 0u || !writes) ? vec4(0.0) : image[pixel.y * p.image.x + pixel.x];
    bool done = !hits || k1 < k0 || acc.a >= p.tf_domain.z;
    // Iso and mixed modes: the previous sample's value along this ray (for the
    // crossing and the gradient along the ray), kept between passes.
    float prev_value = 0.0;
    bool prev_covered = false;
    if (mode != 0u && pc.pass > 0u) {
        vec2 st = ray_state[packet * RAYS + lid];
        prev_value = st.x;
        prev_covered = st.y != 0.0;
    }

    // The packet starts at the first sample any of its rays needs. Every
    // invocation derives the packet's loop state itself from the same shared
    // values, so that all of them take the same exits.
    int k_first = subgroupMin(done ? 0x7fffffff : k0);
    int k_last = subgroupMax(done ? -1 : k1);
    if (subgroupElect()) { xchg_a[gl_SubgroupID] = uint(k_first); xchg_b[gl_SubgroupID] = uint(k_last); }
    if (lid == 0u) { interest_node = state.y; }
    barrier();
    int f = 0x7fffffff, l = -1;
    for (uint s = 0u; s < gl_NumSubgroups; ++s) { f = min(f, int(xchg_a[s])); l = max(l, int(xchg_b[s])); }
    barrier();
    bool packet_active = f != 0x7fffffff;
    uint k = pc.pass == 0u ? (packet_active ? uint(max(f, 0)) : 0u) : state.x;
    uint k_end = l < 0 ? 0u : uint(l);
    if (pc.pass > 0u) done = done || int(k) > k1;
    uint spent = 0u;    // loop iterations spent in this pass (uniform over the packet)

    // Ray traversal: one slab per iteration, bounded. Each iteration ends by
    // publishing the next slab's per-subgroup box with its stop flag and loop
    // cost, so one barrier per slab serves both (the node-cache fill and every
    // fetch round add one each).
    bool ray_live;
    vec3 lane_lo, lane_hi;
    vec3 sg_epoch_lo, sg_epoch_hi, sg_half_lo, sg_half_hi;
    // In iso and mixed modes a ray keeps sampling after its own early termination
    // while the packet runs: its neighbours' gradients read its samples.
    slab_box(k, k0, k1, mode == 0u ? done : !hits, origin, dir, step, ray_live, lane_lo, lane_hi, sg_epoch_lo, sg_epoch_hi, sg_half_lo, sg_half_hi);
    // The packet stops when every ray that writes a pixel is done (border rays only serve gradients).
    publish_slab(0u, sg_epoch_lo, sg_epoch_hi, sg_half_lo, sg_half_hi, subgroupAll(!writes || done || int(k) > k1), 0u);
    barrier();
    bool finished = false;
    // The slab cache's current epoch (the same in every invocation).
    bool epoch_valid = false;
    vec3 epoch_lo = vec3(0.0), epoch_hi = vec3(0.0);
    uint epoch_target = 0u, epoch_total = 0u;
    uint epoch_slabs = EPOCH_SLABS;   // halves after an epoch that overflowed, doubles after one that held
    for (uint iteration = 0u; ; ++iteration) {
        // What every subgroup published: the packet's box, whether all rays are done, the last slab's cost.
        vec3 lo = vec3(3.0e38), hi = vec3(-3.0e38), elo = lo, ehi = hi, hlo = lo, hhi = hi;
        bool stop = true;
        uint cost = 0u;
        uint read_at = (iteration & 1u) * 32u;
        for (uint s = 0u; s < gl_NumSubgroups; ++s) {
            lo = min(lo, box_lo[read_at + s]); hi = max(hi, box_hi[read_at + s]);
            elo = min(elo, epoch_box_lo[read_at + s]); ehi = max(ehi, epoch_box_hi[read_at + s]);
            hlo = min(hlo, half_epoch_box_lo[read_at + s]); hhi = max(hhi, half_epoch_box_hi[read_at + s]);
            stop = stop && publish_stop[read_at + s] != 0u;
            cost = max(cost, publish_cost[read_at + s]);
        }
        spent += cost;
        // A slab alone beyond lavapipe's 65535 loop iterations would have been cut short there.
        if (cost > 60000u && lid == 0u) atomicAdd(flags.slab_loop_exceeded, 1u);
        if (stop || k > k_end) { finished = true; break; }
        if (iteration >= p.limits.x) { if (lid == 0u) atomicAdd(flags.slab_loop_exceeded, 1u); finished = true; break; }
        if (spent >= pc.budget) break;   // resumed by the next pass

        uint lane_cost = 64u;   // this slab's loop iterations in this lane (a bound)
        bool any_live = lo.x <= hi.x;
        // Section 4.3: the level whose node edge matches the slab's footprint,
        // taken as the packet's nominal width at the slab's distance (SLAB_EDGE
        // rays t * pixel apart) or its depth, whichever is larger: it depends on
        // the distance only, so neighbouring packets pick the same level (the
        // box of live samples shrinks where rays enter late, and switched
        // levels packet by packet).
        uint target = depth;
        if (use_lod) {
            float footprint = max(float(SLAB_EDGE) * (float(k) + 0.5 * float(SLICES)) * step * cfg.lod.w, float(SLICES) * step);
            float want = footprint * exp2(cfg.lod.x);
            while (target > 0u && level_edge(tree, target) < want) --target;
            // Reported: a coarser level is an approximation (STABILITY.md gives its error).
            if (target < depth && any_live && lid == 0u) atomicAdd(flags.lod_slabs, 1u);
        }
        // The slab cache reuses its particles while the slab stays in the epoch's
        // box; otherwise it fetches for the next epoch's box (or the slab's
        // alone where that box is too large for the node cache).
        bool reuse = use_slab_cache && epoch_valid && target == epoch_target
            && all(greaterThanEqual(lo, epoch_lo)) && all(lessThanEqual(hi, epoch_hi));
        vec3 f_lo = lo, f_hi = hi;
        if (use_slab_cache && !reuse) {
            epoch_valid = false;
            float edge = level_edge(tree, target);
            if (epoch_slabs >= EPOCH_SLABS && elo.x <= ehi.x && edge >= box_size(elo, ehi)) { f_lo = elo; f_hi = ehi; }
            else if (epoch_slabs >= EPOCH_SLABS / 2u && hlo.x <= hhi.x && edge >= box_size(hlo, hhi)) { f_lo = hlo; f_hi = hhi; }
        }
        bool cache_ok = use_node_cache && any_live;
        // The node cache holds 2 nodes per axis at most.
        if (cache_ok && level_edge(tree, target) < box_size(f_lo, f_hi)) cache_ok = false;
        vec3 mid = 0.5 * (f_lo + f_hi);

        // Sections 4.1-4.2 and appendix A, by the first subgroup alone (so the
        // other subgroups wait at one barrier): the key stack of the mid-point,
        // the node of interest, the nodes of the slab's 8 corners, the cache.
        if (cache_ok && !reuse) {
            if (gl_SubgroupID == 0u) {
                uint lane = gl_SubgroupInvocationID;
                // Appendix A: one level per invocation, combined by a subgroup prefix sum.
                uvec3 mc = uvec3(node_coords(tree, mid, depth));
                uint carry = 0u;
                for (uint first = 0u; first <= depth; first += gl_SubgroupSize) {
                    uint level = first + lane;
                    uint code = 0u;
                    if (level >= 1u && level <= depth) {
                        uint bit = depth - level;
                        code = (((mc.x >> bit) & 1u) << 2u | ((mc.y >> bit) & 1u) << 1u | ((mc.z >> bit) & 1u)) << (3u * bit);
                    }
                    uint prefix = carry + subgroupInclusiveAdd(code);   // the path bits of levels 1..level
                    if (level <= depth && level < 16u) key_stack[level] = (prefix >> (3u * (depth - level))) & 7u;
                    carry += subgroupAdd(code);
                }
                if (lane == 0u) { cache_count = 0u; cache_overflow = 0u; fill_cost = 0u; }
                subgroupMemoryBarrierShared();
                subgroupBarrier();
                if (lane == 0u) {
                    // First slab: descend along the key stack; later: walk from the previous node.
                    uint node = interest_node == NONE ? descend_key_stack(target) : walk(interest_node, mid, target);
                    if (node == NONE) { atomicAdd(flags.walk_exceeded, 1u); node = descend_key_stack(target); }
                    interest_node = node;
                }
                subgroupMemoryBarrierShared();
                subgroupBarrier();
                for (uint c = lane; c < 8u; c += gl_SubgroupSize) {
                    vec3 corner = vec3((c & 4u) != 0u ? f_hi.x : f_lo.x, (c & 2u) != 0u ? f_hi.y : f_lo.y, (c & 1u) != 0u ? f_hi.z : f_lo.z);
                    uint node = walk(interest_node, corner, target);
                    if (node == NONE) { atomicAdd(flags.walk_exceeded, 1u); node = walk(0u, corner, target); }
                    xchg_a[c] = node;
                }
                subgroupMemoryBarrierShared();
                subgroupBarrier();
                if (lane == 0u) {
                    for (uint c = 0u; c < 8u; ++c) {
                        uint node = xchg_a[c];
                        if (node == NONE) { cache_overflow = 1u; continue; }
                        uint lod_here = (use_lod && nodes[node].level == target && target < depth) ? 1u : 0u;
                        if (use_influence) {
                            cache_insert(node, lod_here);
                            // Ancestors hold the references of larger particles.
                            for (uint a = nodes[node].parent, up = 0u; a != NONE && up < 16u; a = nodes[a].parent, ++up)
                                if (nodes[a].own_count > 0u) cache_insert(a, 0u);
                        } else {
                            // Without the influence cache: the 27-neighbourhood of every level's node.
                            for (uint a = node, up = 0u; a != NONE && up < 16u; a = nodes[a].parent, ++up) {
                                uint la = (a == node) ? lod_here : 0u;
                                for (uint j = 0u; j < 27u; ++j) {
                                    uint q = neighbours[27u * a + j];
                                    if (q != NONE && (nodes[q].own_count > 0u || (la != 0u && nodes[q].lod_count > 0u))) cache_insert(q, la);
                                }
                            }
                        }
                    }
                    if (cache_overflow != 0u) atomicAdd(flags.gather_exceeded, 1u);
                    // The slab cache's view of the cached lists: own lists first, then LOD lists.
                    uint own = 0u, lod = 0u;
                    for (uint c = 0u; c < cache_count; ++c) {
                        OctreeNode n = nodes[cache_node[c]];
                        cache_own_start[c] = own;
                        cache_lod_start[c] = lod;
                        cache_own_first[c] = n.own_start;
                        cache_lod_first[c] = n.lod_start;
                        cache_key[c] = ivec4(key_coords(n.key), int(n.level));
                        cache_box_lo[c] = ivec4(node_coords(tree, f_lo, n.level), 0);
                        own += n.own_count;
                        lod += cache_use_lod[c] != 0u ? n.lod_count : 0u;
                    }
                    cache_own_start[cache_count] = own;
                    cache_lod_start[cache_count] = lod;
                }
            }
            barrier();
            if (cache_overflow != 0u) cache_ok = false;
            lane_cost += fill_cost + 256u;   // the walks and the fill, done by the first subgroup
        }

        // Field reconstruction: every sample's weighted sums (eq. 1).
        float num[SLICES], den[SLICES];
        for (uint s = 0u; s < SLICES; ++s) { num[s] = 0.0; den[s] = 0.0; }
        vec3 xs[SLICES];   // this ray's sample positions in the slab
        for (uint s = 0u; s < SLICES; ++s) xs[s] = origin + (float(k + s) * step) * dir;
        uint live_mask = 0u;
        for (uint s = 0u; s < SLICES; ++s)
            if (ray_live && int(k + s) >= k0 && int(k + s) <= k1) live_mask |= 1u << s;
        bool all_empty = true;
        if (cache_ok && use_slab_cache) {
            // Slab cache: the packet fetches the references of every cached node
            // together and keeps, in shared memory and in a fixed order, each
            // particle whose support meets the slab once (a particle referenced
            // by several cached nodes of its level is kept from the first). Each
            // subgroup then adds every kept particle that meets its own rays'
            // samples to all of them: the union of the cached lists holds every
            // particle within reach of any slab sample, and one farther away
            // weighs zero. Subgroups pick their particles by ballot, so a
            // particle outside a subgroup's box costs it no loop iteration
            // (on CPU drivers a masked branch saves nothing; a shorter loop does).
            if (!reuse) {
                uint total_own = cache_own_start[cache_count];
                uint total_lod = cache_lod_start[cache_count];
                SlabGather g = SlabGather(kernel, interpolant, f_lo, f_hi, use_influence);
                uint fill = 0u;   // this subgroup's region
                bool flushed = false;
                uint rounds = 0u;
                uint slot = 0u;
                for (uint base = 0u; base < total_own; base += FETCH_PER_LANE * RAYS) {
                    if (rounds++ > 0u) lane_cost += slab_flush_if_full(xs, live_mask, g, num, den, fill, flushed);
                    lane_cost += slab_fetch_round(false, base, total_own, slot, g, fill);
                    barrier();
                }
                slot = 0u;
                for (uint base = 0u; base < total_lod; base += FETCH_PER_LANE * RAYS) {
                    if (rounds++ > 0u) lane_cost += slab_flush_if_full(xs, live_mask, g, num, den, fill, flushed);
                    lane_cost += slab_fetch_round(true, base, total_lod, slot, g, fill);
                    barrier();
                }
                epoch_valid = !flushed && rounds > 0u;
                epoch_slabs = flushed ? max(epoch_slabs / 2u, 1u) : min(epoch_slabs * 2u, EPOCH_SLABS);
                epoch_lo = f_lo; epoch_hi = f_hi;
                epoch_target = target;
                epoch_total = rounds > 0u ? total_own + total_lod : 0u;
            }
            if (epoch_total > 0u) {
                all_empty = false;
                lane_cost += slab_accumulate(xs, live_mask, SlabGather(kernel, interpolant, lo, hi, use_influence), num, den);
            }
        } else if (cache_ok) {
            // No slab cache: each sample gathers on its own from its nodes.
            for (uint c = 0u; c < cache_count; ++c) {
                uint node = cache_node[c];
                OctreeNode n = nodes[node];
                bool lod_list = cache_use_lod[c] != 0u;
                if (n.own_count > 0u || (lod_list && n.lod_count > 0u)) all_empty = false;
                lane_cost += (n.own_count + (lod_list ? n.lod_count : 0u)) * SLICES + 8u;
                uint mask = 0u;
                for (uint s = 0u; s < SLICES; ++s)
                    if ((live_mask & (1u << s)) != 0u && sample_uses(node, origin + (float(k + s) * step) * dir, use_influence)) mask |= 1u << s;
                for (uint s = 0u; s < SLICES; ++s) {
                    uint one = mask & (1u << s);
                    if (one == 0u) continue;
                    vec3 x = origin + (float(k + s) * step) * dir;
                    cull_lo = x; cull_hi = x;
                    gather_list(n.own_start, n.own_count, false, !use_influence, origin, dir, step, k, one, kernel, interpolant, num, den);
                    if (lod_list) gather_list(n.lod_start, n.lod_count, true, !use_influence, origin, dir, step, k, one, kernel, interpolant, num, den);
                }
            }
        } else if (any_live) {
            // No node cache (or a slab too large for it): every ray walks the tree for its own samples.
            all_empty = false;
            cull_lo = lane_lo; cull_hi = lane_hi;
            uint last = 0u;
            for (uint s = 0u; s < SLICES; ++s) {
                if ((live_mask & (1u << s)) == 0u) continue;
                vec3 x = origin + (float(k + s) * step) * dir;
                uint node = walk(last, x, target);
                if (node == NONE) { atomicAdd(flags.walk_exceeded, 1u); node = walk(0u, x, target); }
                if (node == NONE) continue;
                last = node;
                // Samples further along the ray in the same node share its reads (slab cache on).
                uint mask = 0u;
                for (uint s2 = s; s2 < SLICES; ++s2) {
                    if ((live_mask & (1u << s2)) == 0u) continue;
                    if (s2 == s || (use_slab_cache && node_holds(node, origin + (float(k + s2) * step) * dir))) mask |= 1u << s2;
                }
                live_mask &= ~mask;
                bool lod_here = use_lod && nodes[node].level == target && target < depth;
                for (uint a = node, up = 0u; a != NONE && up < 16u; a = nodes[a].parent, ++up) {
                    bool la = lod_here && a == node;
                    lane_cost += 80u;
                    if (use_influence) {
                        OctreeNode n = nodes[a];
                        lane_cost += n.own_count + (la ? n.lod_count : 0u);
                        gather_list(n.own_start, n.own_count, false, false, origin, dir, step, k, mask, kernel, interpolant, num, den);
                        if (la) gather_list(n.lod_start, n.lod_count, true, false, origin, dir, step, k, mask, kernel, interpolant, num, den);
                    } else {
                        for (uint j = 0u; j < 27u; ++j) {
                            uint q = neighbours[27u * a + j];
                            if (q == NONE) continue;
                            OctreeNode n = nodes[q];
                            lane_cost += n.own_count + (la ? n.lod_count : 0u) + 2u;
                            gather_list(n.own_start, n.own_count, false, true, origin, dir, step, k, mask, kernel, interpolant, num, den);
                            if (la) gather_list(n.lod_start, n.lod_count, true, true, origin, dir, step, k, mask, kernel, interpolant, num, den);
                        }
                    }
                }
            }
        }
        if (mode != 0u) {
            // The slab cache in shared memory, for the gradients of iso and mixed shading.
            for (uint s = 0u; s < SLICES; ++s) {
                slab_num[s * RAYS + lid] = num[s];
                slab_den[s * RAYS + lid] = den[s];
            }
            barrier();
        }

        // Compositing, front to back, slice by slice.
        if (ray_live) {
            for (uint s = 0u; s < SLICES && !done; ++s) {
                int ks = int(k + s);
                if (ks < k0 || ks > k1) continue;
                float dsum = den[s];
                bool covered = dsum > 0.0;
                float value = covered ? (interpolant == 1u ? num[s] : num[s] / dsum) : 0.0;
                if (mode != 0u) {
                    float iso = cfg.lod.y;
                    if (covered && prev_covered && ((prev_value < iso) != (value < iso))) {
                        // Section 6: the eye-space gradient from the slab cache, central
                        // differences with the neighbouring rays' samples k (spaced
                        // t * pixel apart) and the backward difference along the ray.
                        float right = local.x + 1u < SLAB_EDGE ? slab_value(s, lid + 1u, interpolant, value) : value;
                        float left = local.x > 0u ? slab_value(s, lid - 1u, interpolant, value) : value;
                        float below = local.y + 1u < SLAB_EDGE ? slab_value(s, lid + SLAB_EDGE, interpolant, value) : value;
                        float above = local.y > 0u ? slab_value(s, lid - SLAB_EDGE, interpolant, value) : value;
                        float spacing = max(float(ks) * step * cfg.lod.w, 1e-30);
                        vec3 g = vec3((right - left) / (2.0 * spacing), (above - below) / (2.0 * spacing), (value - prev_value) / step);
                        composite_surface(p, iso, view_alignment(g), mode == 1u ? 1.0 : cfg.lod.z, acc);
                    }
                    prev_value = value;
                    prev_covered = covered;
                }
                if (covered && mode != 1u) composite(p, value, dsum, acc);
                if (acc.a >= p.tf_domain.z && writes) done = true;
                if (ks >= k1) done = true;
            }
        }

        // Ray traversal decisions for the whole packet: early termination, and
        // skipping the empty nodes (advance to where the first ray leaves them).
        uint next = k + SLICES;
        if (cache_ok && all_empty && any_live) {
            // Every live sample lies in an empty node. Each ray may skip to where it
            // leaves the node holding its last sample; a ray that has not entered
            // yet may skip to its entry. The packet takes the smallest.
            uint limit = 0xFFFFFFFFu;
            if (ray_live) {
                uint s_last = uint(findMSB(live_mask | 1u));
                uint node = walk(interest_node, xs[s_last], target);
                if (node != NONE) {
                    OctreeNode n = nodes[node];
                    float e = level_edge(tree, n.level);
                    vec3 nlo = tree.origin_edge.xyz + vec3(key_coords(n.key)) * e;
                    float te, tx;
                    limit = ray_box(origin, dir, nlo, nlo + e, te, tx) ? uint(max(floor(tx / step), 0.0)) : k + SLICES;
                } else {
                    limit = k + SLICES;
                }
            } else if (!done && k0 >= int(k + SLICES)) {
                limit = uint(k0);
            }
            limit = subgroupMin(limit);
            if (subgroupElect()) xchg_a[gl_SubgroupID] = limit;
            barrier();
            uint m = 0xFFFFFFFFu;
            for (uint s = 0u; s < gl_NumSubgroups; ++s) m = min(m, xchg_a[s]);
            if (m != 0xFFFFFFFFu) next = max(next, m);
            if (next > k + SLICES) prev_covered = false;   // the samples skipped lie in empty nodes
        }
        k = next;
        // Publish the next slab's box, whether every ray of this subgroup is done, and this slab's cost.
        slab_box(k, k0, k1, mode == 0u ? done : !hits, origin, dir, step, ray_live, lane_lo, lane_hi, sg_epoch_lo, sg_epoch_hi, sg_half_lo, sg_half_hi);
        publish_slab((iteration + 1u) & 1u, sg_epoch_lo, sg_epoch_hi, sg_half_lo, sg_half_hi,
                     subgroupAll(!writes || done || int(k) > k1), subgroupMax(lane_cost));
        barrier();
    }
    // The safety net under the cost accounting: a batch lavapipe cut is reported.
    if (loop_limiter_fired(min(pc.budget, 2u) + 1u) && gl_SubgroupInvocationID == 0u) atomicAdd(flags.slab_loop_exceeded, 1u);
    if (writes) image[pixel.y * p.image.x + pixel.x] = acc;
    if (mode != 0u) ray_state[packet * RAYS + lid] = vec2(prev_value, prev_covered ? 1.0 : 0.0);
    if (lid == 0u) {
        packet_state[packet] = uvec4(k, interest_node, finished ? 0u : 1u, 0u);
        if (!finished) active_packets[(pc.pass & 1u) * packet_count + atomicAdd(unfinished[pc.pass].x, 1u)] = packet;
    }
}
