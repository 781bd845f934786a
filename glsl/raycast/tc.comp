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
//  - LOD (section 4.3): the slab's extent picks the level whose node edge
//    matches it; there the merged particles replace the finer ones.
//  - Empty-space skipping and early ray termination for the whole packet.
// Each switch in TcParams.switches removes exactly one mechanism.
// CPU twin of the image: src/render/reference.rs (the same model, exact).
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_vote : require
#include "octree/common.glsl"
#include "shared/kernels.glsl"

layout(constant_id = 0) const uint SLAB_EDGE = 8u;
layout(constant_id = 1) const uint SLICES = 3u;
layout(constant_id = 2) const uint NODE_CACHE_SLOTS = 16u;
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
layout(std430, set = 0, binding = 19) buffer Unfinished { uint unfinished[]; };
layout(std430, set = 0, binding = 20) readonly buffer LodCounts { float lod_count[]; };   // multiplicity of a LOD particle's weight

layout(push_constant) uniform Push {
    uint pass;      // 0: first pass (initialises the packet), > 0: resume
    uint budget;    // loop iterations a pass may spend (below lavapipe's 65535)
} pc;

#include "shared/ray.glsl"

// ---- shared memory: the slab cache, the node cache, the key stack ---------
// Particles fetched for the current slab (see the slab-cache gather below).
// Each round every invocation examines FETCH_PER_LANE references; a subgroup
// compacts what it keeps into its own region, so a round needs no barrier
// until its particles are read (two barriers per RAYS * FETCH_PER_LANE references).
const uint FETCH_PER_LANE = 8u;
const uint FETCH_CAPACITY = FETCH_PER_LANE * RAYS;
shared vec4 fetched_pos_h[FETCH_CAPACITY];
shared float fetched_value[FETCH_CAPACITY];    // numerator factor (m q, or V q)
shared float fetched_weight[FETCH_CAPACITY];   // denominator factor m
shared uint fetched_slot[FETCH_CAPACITY];
shared uint fetched_count[64];            // per subgroup
shared uint cache_list_start[NODE_CACHE_SLOTS];   // references of each slot: own list then LOD list
shared uint cache_list_own[NODE_CACHE_SLOTS];
shared uint cache_list_len[NODE_CACHE_SLOTS];
shared uint cache_list_lod[NODE_CACHE_SLOTS];
shared float slab_num[SLICES * RAYS];     // sum q_i W (or V_i q_i W) per slab sample
shared float slab_den[SLICES * RAYS];     // sum W per slab sample
shared uint cache_node[NODE_CACHE_SLOTS]; // node index of each cached node
shared uint cache_use_lod[NODE_CACHE_SLOTS];
shared uint cache_count;
shared uint cache_overflow;
shared uint key_stack[16];                // shuffled key of the node holding the mid-point, per level
shared uint interest_node;                // the current node of interest
shared vec3 box_lo[32];
shared vec3 box_hi[32];
// Integers are exchanged through integer arrays: small integers punned into
// floats are denormals, which drivers may flush to zero.
shared uint xchg_a[32];
shared uint xchg_b[32];
shared uint xchg_c[32];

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

void main() {
    RenderParams p = params;
    TcParams cfg = tc;
    bool use_node_cache = cfg.switches.x != 0u;
    bool use_influence = cfg.switches.y != 0u;
    bool use_slab_cache = cfg.switches.z != 0u;
    bool use_lod = cfg.switches.w != 0u;
    uint mode = cfg.mode.x;
    uint stride = cfg.mode.y;
    uint border = (SLAB_EDGE - stride) / 2u;
    uint lid = gl_LocalInvocationIndex;
    uvec2 local = uvec2(lid % SLAB_EDGE, lid / SLAB_EDGE);
    ivec2 pixel_i = ivec2(gl_WorkGroupID.xy * stride + local) - int(border);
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
    uint packet = gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x;
    uvec4 state = pc.pass == 0u ? uvec4(0u, NONE, 1u, 0u) : packet_state[packet];
    if (state.z == 0u) return;   // this packet finished in an earlier pass (uniform)
    vec4 acc = (pc.pass == 0u || !in_image) ? vec4(0.0) : image[pixel.y * p.image.x + pixel.x];
    bool done = !hits || k1 < k0 || acc.a >= p.tf_domain.z;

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

    // Ray traversal: one slab per iteration, bounded.
    for (uint iteration = 0u; iteration < p.limits.x && packet_active && k <= k_end && spent < pc.budget; ++iteration) {
        uint lane_cost = 64u;   // this slab's loop iterations in this lane (a bound)
        bool ray_live = !done && int(k + SLICES) > k0 && int(k) <= k1;

        // Slab extent: the box of every live sample of the packet.
        vec3 lo = vec3(3.0e38), hi = vec3(-3.0e38);
        if (ray_live) {
            for (uint s = 0u; s < SLICES; ++s) {
                vec3 x = origin + (float(k + s) * step) * dir;
                lo = min(lo, x); hi = max(hi, x);
            }
        }
        vec3 lane_lo = lo, lane_hi = hi;
        lo = subgroupMin(lo); hi = subgroupMax(hi);
        cull_lo = lo; cull_hi = hi;   // the subgroup's samples
        if (subgroupElect()) { box_lo[gl_SubgroupID] = lo; box_hi[gl_SubgroupID] = hi; }
        barrier();
        for (uint s = 0u; s < gl_NumSubgroups; ++s) { lo = min(lo, box_lo[s]); hi = max(hi, box_hi[s]); }
        bool any_live = lo.x <= hi.x;
        vec3 extent = max(hi - lo, vec3(0.0));
        float slab_size = max(extent.x, max(extent.y, extent.z));
        // Section 4.3: the level whose node edge matches the slab's footprint.
        uint target = depth;
        if (use_lod) {
            float want = slab_size * exp2(cfg.lod.x);
            while (target > 0u && level_edge(tree, target) < want) --target;
        }
        bool cache_ok = use_node_cache && any_live;
        if (cache_ok && level_edge(tree, target) < slab_size) cache_ok = false;   // the slab spans more than 2 nodes per axis
        vec3 mid = 0.5 * (lo + hi);

        // Appendix A: the stack of shuffled keys of the mid-point, one level per
        // invocation, combined with a subgroup prefix sum (through shared memory).
        uvec3 mc = uvec3(node_coords(tree, mid, depth));
        uint code = 0u;
        if (lid >= 1u && lid <= depth) {
            uint bit = depth - lid;
            code = (((mc.x >> bit) & 1u) << 2u | ((mc.y >> bit) & 1u) << 1u | ((mc.z >> bit) & 1u)) << (3u * (depth - lid));
        }
        uint inclusive = subgroupInclusiveAdd(code);
        uint sub_total = subgroupAdd(code);
        barrier();
        if (subgroupElect()) xchg_a[gl_SubgroupID] = sub_total;
        barrier();
        uint before = 0u;
        for (uint s = 0u; s < gl_SubgroupID; ++s) before += xchg_a[s];
        if (lid <= depth && lid < 16u) {
            uint prefix = before + inclusive;                  // the path bits of levels 1..lid
            key_stack[lid] = (prefix >> (3u * (depth - lid))) & 7u;
        }
        if (lid == 0u) { cache_count = 0u; cache_overflow = 0u; fill_cost = 0u; }
        barrier();

        // Section 4.2: the node of interest, then the nodes of the slab's 8 corners.
        if (cache_ok) {
            if (lid == 0u) {
                // First slab: descend along the key stack; later: walk from the previous node.
                uint node = interest_node == NONE ? descend_key_stack(target) : walk(interest_node, mid, target);
                if (node == NONE) { atomicAdd(flags.walk_exceeded, 1u); node = descend_key_stack(target); }
                interest_node = node;
            }
            barrier();
            if (lid < 8u) {
                vec3 corner = vec3((lid & 4u) != 0u ? hi.x : lo.x, (lid & 2u) != 0u ? hi.y : lo.y, (lid & 1u) != 0u ? hi.z : lo.z);
                uint node = walk(interest_node, corner, target);
                if (node == NONE) { atomicAdd(flags.walk_exceeded, 1u); node = walk(0u, corner, target); }
                xchg_b[lid] = node;
            }
            barrier();
            if (lid == 0u) {
                for (uint c = 0u; c < 8u; ++c) {
                    uint node = xchg_b[c];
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
            }
            barrier();
            if (cache_overflow != 0u) cache_ok = false;
            lane_cost += fill_cost + 256u;   // the walks and the fill, done by the first subgroup
        }

        // Field reconstruction into the slab cache.
        float num[SLICES], den[SLICES];
        for (uint s = 0u; s < SLICES; ++s) { num[s] = 0.0; den[s] = 0.0; }
        uint live_mask = 0u;
        for (uint s = 0u; s < SLICES; ++s)
            if (ray_live && int(k + s) >= k0 && int(k + s) <= k1) live_mask |= 1u << s;
        bool all_empty = true;
        if (cache_ok && use_slab_cache) {
            // Slab cache: the packet fetches the references of every cached node
            // together, keeps those whose support meets the slab (in shared
            // memory, in a fixed order), and every ray then adds each kept
            // particle to all of its samples that lie in that particle's node.
            // Bit c of slots_lo/slots_hi[s]: sample s uses cached node c (two words for 64 slots).
            uint slots_lo[SLICES], slots_hi[SLICES];
            for (uint s = 0u; s < SLICES; ++s) { slots_lo[s] = 0u; slots_hi[s] = 0u; }
            for (uint c = 0u; c < cache_count; ++c)
                for (uint s = 0u; s < SLICES; ++s)
                    if ((live_mask & (1u << s)) != 0u && sample_uses(cache_node[c], origin + (float(k + s) * step) * dir, use_influence)) {
                        if (c < 32u) slots_lo[s] |= 1u << c; else slots_hi[s] |= 1u << (c - 32u);
                    }
            if (lid == 0u) {
                uint off = 0u;
                for (uint c = 0u; c < cache_count; ++c) {
                    OctreeNode n = nodes[cache_node[c]];
                    uint len = n.own_count + (cache_use_lod[c] != 0u ? n.lod_count : 0u);
                    cache_list_start[c] = off;
                    cache_list_own[c] = n.own_start;
                    cache_list_lod[c] = n.lod_start;
                    cache_list_len[c] = n.own_count;
                    off += len;
                }
                xchg_c[31] = off;
            }
            barrier();
            uint total = xchg_c[31];
            if (total > 0u) all_empty = false;
            lane_cost += cache_count * SLICES * (depth + 4u);   // the membership tests above
            uint region = gl_SubgroupID * FETCH_PER_LANE * gl_SubgroupSize;
            for (uint base = 0u; base < total; base += FETCH_CAPACITY) {
                uint fill = 0u;
                for (uint i = 0u; i < FETCH_PER_LANE; ++i) {
                    uint t = base + i * RAYS + lid;
                    bool keep = false;
                    vec4 pp = vec4(0.0);
                    float pq = 0.0;
                    float pm = 1.0;
                    uint slot = 0u;
                    if (t < total) {
                        while (slot + 1u < cache_count && cache_list_start[slot + 1u] <= t) ++slot;
                        uint e = t - cache_list_start[slot];
                        bool lod = e >= cache_list_len[slot];
                        uint v = lod ? lod_entry_values[cache_list_lod[slot] + e - cache_list_len[slot]] : entry_values[cache_list_own[slot] + e];
                        uint j = v & ~HOME_FLAG;
                        if (use_influence || (v & HOME_FLAG) != 0u) {
                            pp = lod ? lod_pos_h[j] : pos_h[j];
                            pq = lod ? lod_value[j] : value[j];
                            pm = lod ? lod_count[j] : 1.0;
                            pq = interpolant == 1u ? pq * (lod ? lod_volume[j] : volume[j]) : pq * pm;
                            keep = pp.w > 0.0 && all(greaterThanEqual(pp.xyz + pp.w, lo)) && all(lessThanEqual(pp.xyz - pp.w, hi));
                        }
                    }
                    uint rank = subgroupExclusiveAdd(keep ? 1u : 0u);
                    if (keep) {
                        fetched_pos_h[region + fill + rank] = pp;
                        fetched_value[region + fill + rank] = pq;
                        fetched_weight[region + fill + rank] = pm;
                        fetched_slot[region + fill + rank] = slot;
                    }
                    fill += subgroupAdd(keep ? 1u : 0u);
                }
                if (subgroupElect()) fetched_count[gl_SubgroupID] = fill;
                barrier();
                uint read = 0u;
                for (uint g = 0u; g < gl_NumSubgroups; ++g) {
                    uint start = g * FETCH_PER_LANE * gl_SubgroupSize;
                    uint count = fetched_count[g];
                    read += count;
                    for (uint i = start; i < start + count; ++i) {
                        vec4 q4 = fetched_pos_h[i];
                        uint c = fetched_slot[i];
                        float h2 = q4.w * q4.w;
                        for (uint s = 0u; s < SLICES; ++s) {
                            if (((c < 32u ? slots_lo[s] >> c : slots_hi[s] >> (c - 32u)) & 1u) == 0u) continue;
                            vec3 d = origin + (float(k + s) * step) * dir - q4.xyz;
                            float d2 = dot(d, d);
                            if (d2 < h2) {
                                float w = kernel_weight(kernel, d2, q4.w);
                                num[s] += fetched_value[i] * w;
                                den[s] += fetched_weight[i] * w;
                            }
                        }
                    }
                }
                lane_cost += read + FETCH_PER_LANE * (4u + cache_count) + 2u * gl_NumSubgroups;
                barrier();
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
        for (uint s = 0u; s < SLICES; ++s) {
            slab_num[s * RAYS + lid] = num[s];
            slab_den[s * RAYS + lid] = den[s];
        }
        barrier();

        // Compositing, front to back, slice by slice.
        if (ray_live) {
            for (uint s = 0u; s < SLICES && !done; ++s) {
                int ks = int(k + s);
                if (ks < k0 || ks > k1) continue;
                float dsum = slab_den[s * RAYS + lid];
                if (dsum > 0.0) {
                    float nsum = slab_num[s * RAYS + lid];
                    composite(p, interpolant == 1u ? nsum : nsum / dsum, dsum, acc);
                    if (acc.a >= p.tf_domain.z) done = true;
                }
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
                vec3 x = origin + (float(k + s_last) * step) * dir;
                uint node = walk(interest_node, x, target);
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
            barrier();
            if (subgroupElect()) xchg_a[gl_SubgroupID] = limit;
            barrier();
            uint m = 0xFFFFFFFFu;
            for (uint s = 0u; s < gl_NumSubgroups; ++s) m = min(m, xchg_a[s]);
            barrier();
            if (m != 0xFFFFFFFFu) next = max(next, m);
        }
        bool all_done = subgroupAll(done || int(k + SLICES) > k1);
        uint batch_cost = subgroupMax(lane_cost);
        if (subgroupElect()) { xchg_b[gl_SubgroupID] = all_done ? 1u : 0u; xchg_c[gl_SubgroupID] = batch_cost; }
        barrier();
        bool stop = true;
        uint cost = 0u;
        for (uint s = 0u; s < gl_NumSubgroups; ++s) { stop = stop && xchg_b[s] != 0u; cost = max(cost, xchg_c[s]); }
        barrier();
        spent += cost;
        // A slab alone beyond lavapipe's 65535 loop iterations would have been cut short there.
        if (cost > 60000u && lid == 0u) atomicAdd(flags.slab_loop_exceeded, 1u);
        k = next;
        if (stop) packet_active = false;
        if (iteration + 1u == p.limits.x && lid == 0u) atomicAdd(flags.slab_loop_exceeded, 1u);
    }
    bool finished = !packet_active || k > k_end;
    if (writes) image[pixel.y * p.image.x + pixel.x] = acc;
    if (lid == 0u) {
        packet_state[packet] = uvec4(k, interest_node, finished ? 0u : 1u, 0u);
        if (!finished) atomicAdd(unfinished[pc.pass], 1u);
    }
}
