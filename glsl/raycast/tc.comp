#version 460
// The topology-cached raycaster (sections 3-6). One workgroup per packet of
// SLAB_EDGE x SLAB_EDGE rays; each subgroup of the packet reconstructs, per
// step of its main loop, one slab of SLICES samples per ray, all its rays at
// the same sample indices k.
//  - Node cache (section 4): the subgroup's slab box is bounded from its
//    corner rays; the nodes of the target level that hold the box's corners
//    (2 per axis at most: the box fits a node) are reached from the node of
//    interest by the stackless walk of section 4.1 on each corner's
//    shuffled-key stack (appendix A, a subgroup prefix sum), and, with the
//    ancestors that hold larger particles, are the slab's node cache. It
//    lives in registers: every invocation of the subgroup follows the same
//    nodes, so each node is read once per subgroup and broadcast by nothing.
//  - Influence cache (section 5): a node's references are every particle
//    whose support overlaps it, so a sample needs no neighbour node.
//  - Slab cache (section 6): each particle read contributes to every sample
//    of the slab its support reaches. The subgroup reads a cached node's list
//    in rounds of references, one per invocation, keeps by ballot the
//    particles whose support meets its rays' capsule (each once: from the
//    lowest node of its level that meets the slab's box), and then every invocation takes
//    each kept particle (the same texel for all) and adds it to its SLICES
//    samples from the particle's distance along the ray and from the ray. No
//    shared memory holds particles and DVR has no barrier at all.
//    The slab's weighted sums stay in registers; iso and mixed modes put them
//    in shared memory for the gradients.
//  - LOD (section 4.3): the slab's footprint picks the level whose node edge
//    matches it; there the merged particles replace the finer ones.
//  - Empty-space skipping and early ray termination, per subgroup in DVR
//    (subgroups never wait for each other), for the whole packet in iso and
//    mixed modes (whose rays advance in step).
// Each switch (specialization constants 4-7) removes exactly one mechanism:
// without the node cache each ray finds its own nodes, without the influence
// cache a sample reads the home lists of every node within reach, without
// the slab cache each sample reads its particles on its own.
// CPU twin of the image: src/render/reference.rs (the same model, exact).
// Cost model that shaped it (lavapipe, Mesa 22.3): both sides of every `if`
// run (masked), a loop runs one more body than its longest lane needs unless
// it is a do-while, a storage-buffer or shared access costs one step per
// invocation while a texel fetch is one vector gather. So the per-slab code
// is short and straight, rare paths are loops that run zero extra bodies in
// the common case, and particles are read as uniform texel buffers.
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_vote : require
#extension GL_KHR_shader_subgroup_ballot : require
#extension GL_KHR_shader_subgroup_shuffle : require
// [[unroll]]: a loop over the slab's slices or a box's corners indexes small
// private arrays, which unrolled stay in registers (indexed at run time they
// would go to per-invocation scratch memory).
#extension GL_EXT_control_flow_attributes : require
#include "octree/common.glsl"
#include "shared/kernels.glsl"

layout(constant_id = 0) const uint SLAB_EDGE = 8u;
layout(constant_id = 1) const uint SLICES = 3u;
// The switches of Table 1 and the render mode, as specialization constants:
// each variant holds only its own code.
layout(constant_id = 4) const bool NODE_CACHE = true;
layout(constant_id = 5) const bool INFLUENCE_CACHE = true;
layout(constant_id = 6) const bool SLAB_CACHE = true;
layout(constant_id = 7) const bool LEVEL_OF_DETAIL = true;
layout(constant_id = 8) const uint MODE = 0u;   // 0 dvr, 1 iso, 2 mixed
layout(constant_id = 9) const uint KERNEL = 0u; // KERNEL_WENDLAND_C2 or KERNEL_CUBIC_SPLINE
layout(constant_id = 10) const uint INTERPOLANT = 0u; // 0 Shepard, 1 SPH
// Chunks of references one pass of a round reads: the subgroup size over
// CHUNK where the host knows that every subgroup has the device's one size
// (lavapipe 8: 1, NVIDIA 32: 4, AMD 64: 8), so the per-pass loops fold away;
// 0 where subgroup sizes may vary: computed at run time.
layout(constant_id = 11) const uint CHUNKS_PER_PASS = 0u;
// Whether the tree's entries carry copies of their particles (entry_pos_h,
// entry_value); without them a reference's particle is read through its index.
layout(constant_id = 12) const bool ENTRY_COPIES = true;
// Rays per invocation: the host picks it so that a subgroup carries about 32
// rays on every device (lavapipe 8: 4, 16-wide subgroups: 2, NVIDIA 32 and
// AMD 64: 1). A node-cache fill, its walks and its reads of the lists then
// serve as many rays on a narrow SIMD as on a GPU's warp; an invocation's
// rays share each particle it takes (one read, one t_p and b^2 per ray).
layout(constant_id = 13) const uint RAYS_PER_LANE = 1u;
// An orthographic camera (RenderParams.limits.w): parallel rays, each from
// its own origin `ray_origin + ray_offs[r]`; a perspective one's rays share
// `ray_origin`, and its offsets, all zero, are folded away.
layout(constant_id = 14) const bool ORTHO = false;
// A 1-D workgroup of SLAB_EDGE^2 / RAYS_PER_LANE invocations, each subgroup a
// compact block of the packet's rays (main): lavapipe numbers subgroups
// reliably only in 1-D workgroups.
layout(local_size_x_id = 3) in;   // the host sets it to SLAB_EDGE * SLAB_EDGE / RAYS_PER_LANE

const uint RAYS = SLAB_EDGE * SLAB_EDGE;
// An invocation's samples of a slab: ray r's slice s is sample r * SLICES + s.
const uint LANE_SAMPLES = RAYS_PER_LANE * SLICES;

// Small parameter blocks are uniform buffers: read once per invocation, a
// uniform-buffer load at a uniform offset is one scalar load (a storage-buffer
// load is one access per invocation on lavapipe).
layout(std430, set = 0, binding = 0) readonly buffer ParamsBuf { OctreeParams tree_block; };
// What the cast reads most is bound as uniform texel buffers: a texel fetch
// is one vector gather (lavapipe turns a storage-buffer load into one access
// per invocation) and reads through the texture cache on GPUs.
layout(set = 0, binding = 1) uniform usamplerBuffer node_texels;      // OctreeNode, 2 texels each
layout(set = 0, binding = 2) uniform usamplerBuffer neighbour_texels; // 27 per node
layout(set = 0, binding = 3) uniform usamplerBuffer entry_values;     // particle | HOME_FLAG
layout(set = 0, binding = 4) uniform samplerBuffer pos_h;             // xyz, h
layout(set = 0, binding = 5) uniform samplerBuffer value;
layout(set = 0, binding = 6) uniform samplerBuffer volume;
layout(set = 0, binding = 7) uniform usamplerBuffer lod_entry_values;
layout(set = 0, binding = 8) uniform samplerBuffer lod_pos_h;
layout(set = 0, binding = 9) uniform samplerBuffer lod_value;
layout(set = 0, binding = 10) uniform samplerBuffer lod_volume;
layout(std430, set = 0, binding = 11) readonly buffer BoundsBuf { Bounds bounds; };
layout(std430, set = 0, binding = 12) readonly buffer RenderBuf { RenderParams params; };
layout(set = 0, binding = 13) uniform samplerBuffer tf_table;   // the transfer function's RGBA entries
layout(std430, set = 0, binding = 14) buffer Image { vec4 image[]; };   // also the accumulator between passes
layout(std430, set = 0, binding = 15) buffer FlagsBuf { Flags flags; };
layout(std430, set = 0, binding = 16) readonly buffer TcBuf { TcParams tc; };
// Resumable traversal: lavapipe ends every loop of a shader once their
// iterations together reach 65535 per SIMD batch, so a subgroup stops at a
// slab boundary when its work budget is spent, saves where it is, and the
// next pass (another dispatch) resumes it. Per ray (every invocation of a
// subgroup keeps the same): x the next k, y the node of interest, z bit 0:
// unfinished, bit 1: the previous sample was covered; w: the previous
// sample's value (iso and mixed modes).
layout(std430, set = 0, binding = 18) buffer TcRays { uvec4 tc_rays[]; };
// Per pass: (packets left unfinished, 1, 1, 0), the next pass's indirect dispatch.
layout(std430, set = 0, binding = 19) buffer Unfinished { uvec4 unfinished[]; };
layout(set = 0, binding = 20) uniform samplerBuffer lod_count;   // multiplicity of a LOD particle's weight
// Two lists of unfinished packets: pass p appends to list p % 2, and pass p + 1 runs that list.
layout(std430, set = 0, binding = 21) buffer ActivePackets { uint active_packets[]; };
// Per chunk of CHUNK influence entries, the box of its supports (octree/chunk_bounds.comp).
layout(set = 0, binding = 22) uniform samplerBuffer chunk_bounds;
// A slab too large for one pass (DVR): its subgroup stops between two rounds
// of references, keeps its partial sums in a slot here and the next pass goes
// on from that round. Word 0 counts the slots taken this frame (a subgroup
// that found none left gives its increment back); slot i holds,
// per invocation, (rounds done, num[SLICES], den[SLICES]).
layout(std430, set = 0, binding = 23) buffer TcPartial { uint partial[]; };
// Per influence entry, a copy of its particle (octree/chunk_bounds.comp): a
// reference's particle is one fetch, not two in a chain through its index.
layout(set = 0, binding = 24) uniform samplerBuffer entry_pos_h;   // xyz, h
layout(set = 0, binding = 25) uniform samplerBuffer entry_value;   // value, volume
// Per LOD particle: the (min, max) of the original values it stands for and
// its node's fill (octree/lod_merge.comp), read by the error tolerance.
layout(set = 0, binding = 26) uniform samplerBuffer lod_range;
layout(set = 0, binding = 27) uniform samplerBuffer lod_fill;
// Per pixel, the distance along its ray to the host's opaque surface
// (embed/depth_limit.comp), 3e38 where none; with Push.limit_per_pixel 0,
// element 0 (NO_RAY_LIMIT) for every pixel (no depth given). A ray takes no sample at or
// beyond it. (No infinity: drivers may compile floats as finite.)
layout(std430, set = 0, binding = 28) readonly buffer RayLimit { float ray_limit[]; };

layout(push_constant) uniform Push {
    uint pass;      // 0: first pass (initialises the packet), > 0: resume
    uint budget;    // loop iterations a pass may spend (below lavapipe's 65535)
    uint packets_x; // packets per image row
    uint limit_per_pixel;   // 1: RayLimit holds one value per pixel, 0: one for all
} pc;

// The octree's frame, read once into a private copy at the start of main (a
// storage-buffer read inside the slab loops would be repeated at every use).
OctreeParams tree;

OctreeNode octree_node(uint i) {
    uvec4 a = texelFetch(node_texels, int(2u * i)), b = texelFetch(node_texels, int(2u * i + 1u));
    return OctreeNode(a.x, a.y, a.z, a.w, b.x, b.y, b.z, b.w);
}
uint octree_neighbour(uint i) { return texelFetch(neighbour_texels, int(i)).x; }

#include "shared/ray.glsl"
#include "shared/work.glsl"
#include "octree/key_stack.glsl"
#include "raycast/tc_shared.glsl"

// Per invocation, in registers: the work counters of this pass (shared/work.glsl).
uint work_tests = 0u, work_useful = 0u, work_kernels = 0u, work_refs = 0u, work_samples = 0u, work_coarse = 0u,
     work_barriers = 0u, work_fills = 0u;

void packet_barrier() {
    barrier();
    ++work_barriers;
}

// This invocation's rays and slab: their directions, the slices' distances,
// the samples' weighted sums, and which of them the sub-box being gathered
// serves (bit r * SLICES + s: ray r's slice s).
vec3 ray_origin;
vec3 ray_offs[RAYS_PER_LANE];
vec3 ray_dirs[RAYS_PER_LANE];
float ts[SLICES];
float acc_num[LANE_SAMPLES], acc_den[LANE_SAMPLES];
uint live_bits;
// The sub-box being gathered (the same in every invocation of the subgroup),
// the target level, the leaf depth and the coarsest level any particle lives at.
vec3 box_lo, box_hi;
uint target_level, leaf_depth, coarsest_home;
uint interpolant;
uint interest;   // the subgroup's node of interest: where the next walk starts
// Pausing inside a slab (uniform over the subgroup): the rounds of references
// the slab has gone through (counted across all its lists), those an earlier
// pass already summed, the loop iterations spent before the slab and in its
// lists so far, and this subgroup's slot in TcPartial.
uint slab_round, skip_rounds, pass_spent, lists_cost, my_slot;
bool may_pause, mid_paused;
uint partial_stride() { return 1u + 2u * LANE_SAMPLES; }
uint partial_slots() { return (uint(partial.length()) - 1u) / (gl_SubgroupSize * partial_stride()); }
uint partial_at() { return 1u + (my_slot * gl_SubgroupSize + gl_SubgroupInvocationID) * partial_stride(); }

void exchange_clear(uint at) {
    exchange[at * X_WORDS + X_STOP] = 1u;
    exchange[at * X_WORDS + X_COST] = 0u;
    exchange[at * X_WORDS + X_SKIP] = 0xFFFFFFFFu;
}
void exchange_clear_all() { exchange_clear(0u); exchange_clear(1u); exchange_clear(2u); }

// The field at slab sample (slice s, ray) from the slab cache; `own` where it has no support.
float slab_value(uint s, uint ray, float own) {
    float d = slab_den[s * RAYS + ray];
    return d > 0.0 ? (interpolant == 1u ? slab_num[s * RAYS + ray] : slab_num[s * RAYS + ray] / d) : own;
}

// The corner of the box [box_lo, box_hi] with bits (x, y, z) = (c >> 2, c >> 1, c) & 1.
vec3 box_corner(uint c) {
    return vec3((c & 4u) != 0u ? box_hi.x : box_lo.x, (c & 2u) != 0u ? box_hi.y : box_lo.y, (c & 1u) != 0u ? box_hi.z : box_lo.z);
}

// Without the influence cache a sample reads every node within reach; with
// it, a LOD particle (spread after the nodes exist, so it may also reference
// keys that are no tree node) counts from the first visited corner node of
// the target level whose LOD list holds it. `visited`: the corners whose node
// is at the target level, gathered before `corner`.
bool lod_counts_here(vec4 p, uint corner, uint visited) {
    ivec3 r_lo = node_coords(tree, p.xyz - p.w, target_level), r_hi = node_coords(tree, p.xyz + p.w, target_level);
    bool here = true;
    [[unroll]] for (uint c = 0u; c < 8u; ++c) {
        ivec3 cell = node_coords(tree, box_corner(c), target_level);
        if (c < corner && ((visited >> c) & 1u) != 0u && all(greaterThanEqual(cell, r_lo)) && all(lessThanEqual(cell, r_hi)))
            here = false;
    }
    return here;
}

// Reference e of a node's own list or (`lod`) of a LOD list: its entry
// (particle | HOME_FLAG), whether its particle is copied next to it (own
// lists, where the tree has the copies), and its particle's position and h,
// from the copy or through the entry's particle j.
uint entry_value_of(uint e, bool lod) {
    return lod ? texelFetch(lod_entry_values, int(e)).x : texelFetch(entry_values, int(e)).x;
}
bool entry_copied(bool lod) { return !lod && ENTRY_COPIES; }
vec4 entry_pos_h_of(uint e, uint j, bool lod) {
    return lod ? texelFetch(lod_pos_h, int(j)) : entry_copied(lod) ? texelFetch(entry_pos_h, int(e)) : texelFetch(pos_h, int(j));
}

// The subgroup's rays as a capsule: every direction of its block lies within
// `cone_chord` (a chord of the unit sphere) of `cone_dir`, so its samples at
// t_a..t_b lie within t_b * cone_chord of the segment cone_dir * [t_a, t_b].
// A particle whose support misses that capsule meets none of them: on an
// oblique view the capsule is much tighter than the segment's box.
vec3 cone_dir;
float cone_chord;
// Orthographic: the block's rays run along cone_dir from origins within
// rect_radius of ray_origin + rect_centre (the capsule's axis); the capsule's
// axis starts at ray_origin + cap_off.
vec3 rect_centre;
float rect_radius;
vec3 cap_off;
vec3 cap_dir;
float cap_ta, cap_tb, cap_r;
float slice_step;   // the slab's sample spacing

// A kept particle reaches the slices within reach_per_h * h + reach_base
// of its distance along cap_dir (gather_list; set by sub_box).
float reach_per_h, reach_base;

// Whether a support (centre p.xyz, radius p.w) reaches into the sub-box's capsule.
bool support_meets_capsule(vec4 p) {
    vec3 rel = p.xyz - ray_origin;
    if (ORTHO) rel -= cap_off;
    float t = clamp(dot(rel, cap_dir), cap_ta, cap_tb);
    vec3 off = rel - t * cap_dir;
    float r = p.w + cap_r;
    return dot(off, off) < r * r;
}

// Adds one list (a node's own or LOD references) to this ray's samples that
// `live_bits` names, for the whole subgroup (uniform control flow). Rounds of
// references: each invocation reads one reference per chunk, the subgroup
// keeps by ballot those whose support meets the sub-box's capsule and that
// this node counts, then every invocation takes each kept particle (a uniform texel
// fetch) and adds it to its samples: per particle the distance along the ray
// t_p and the squared distance from it b2 once, then r^2 = (t - t_p)^2 + b2
// per sample. `home_only`: without the influence cache only a node's own
// (home) particles count. Returns the loop iterations spent.
uint gather_list(uint start, uint count, bool lod, bool home_only, uint level, ivec3 kc, uint corner, uint visited) {
    uint cost = 1u;
    // A round reads 64 references, 8 chunks of CHUNK: 64 bits of `kept`.
    // Each invocation reads one reference per pass over the round's live
    // chunks, so a pass takes size / CHUNK chunks (a subgroup of 128 uses
    // its first 64 invocations).
    uint size = min(gl_SubgroupSize, 64u);
    uint lane = gl_SubgroupInvocationID;
    // The samples this list serves; the others lie so far along the ray
    // (finite: the kernel's factors stay finite) that no support reaches them.
    float t_live[LANE_SAMPLES];
    [[unroll]] for (uint i = 0u; i < LANE_SAMPLES; ++i) t_live[i] = ((live_bits >> i) & 1u) != 0u ? ts[i % SLICES] : 1.0e18;
    const uint round_refs = 64u;
    const uint round_chunks = round_refs / CHUNK;
    // (tc runs on subgroups of CHUNK invocations or more: the host checks.)
    uint per_pass = CHUNKS_PER_PASS != 0u ? CHUNKS_PER_PASS : size / CHUNK;
    // Chunk culling uses the chunks' boxes of the original entries (LOD lists are short).
    bool cull = !lod;
    // A particle referenced by several nodes of its level that all meet the
    // box counts from the lowest of them: along each axis the larger of the
    // lowest node its support overlaps and the lowest node the box meets.
    ivec3 box_lo_c = node_coords(tree, box_lo, level);
    uint end = start + count;
    // Rounds start at a chunk boundary; references outside the list are masked.
    uint first = count == 0u ? end : start & ~(CHUNK - 1u);
    uint rounds = (end - first + round_refs - 1u) / round_refs;
    // Rounds an earlier pass summed are skipped whole; a paused slab reads nothing more.
    uint r0 = 0u;
    if (mid_paused) rounds = 0u;
    else if (slab_round + rounds <= skip_rounds) { slab_round += rounds; rounds = 0u; }
    else { r0 = skip_rounds > slab_round ? skip_rounds - slab_round : 0u; slab_round += r0; }
    // Past the pass's budget after a round of its own, the slab pauses (one
    // compare per round: the slot is taken after the slab loop).
    uint allowed = may_pause ? pc.budget - min(pass_spent + lists_cost, pc.budget) : 0xFFFFFFFFu;
    uint r = r0;
    for (; r < rounds; ++r) {
        if (cost > allowed && slab_round > skip_rounds) break;
        uint base = first + r * round_refs;
        ++slab_round;
        ++cost;
        // The round's chunks whose box meets the sub-box, one per invocation.
        uint live = 0u;
        {
            uint c = base / CHUNK + lane;
            bool meets = lane < round_chunks && base + lane * CHUNK < end;
            if (cull && meets) {
                vec3 lo = texelFetch(chunk_bounds, int(2u * c)).xyz, hi = texelFetch(chunk_bounds, int(2u * c + 1u)).xyz;
                meets = all(lessThanEqual(lo, box_hi)) && all(greaterThanEqual(hi, box_lo));
            }
            live = cull ? subgroupBallot(meets).x : (0xFFu >> (8u - min((end - base + CHUNK - 1u) / CHUNK, 8u)));
        }
        uvec2 kept = uvec2(0u);   // bit b: reference base + b is kept
        // (Do-whiles behind an `if`: on a driver that runs every loop one more
        // body than its longest lane needs, a while loop would run a dead one.)
        uint guard = 0u;
        if (live != 0u) do {
            cost += 2u;
            // This invocation's chunk: the (lane / CHUNK)-th live one.
            uint mine = live;
            [[unroll]] for (uint i = 0u; i < 7u; ++i) if (i + 1u < per_pass && i < lane / CHUNK) mine &= mine - 1u;
            uint c = mine == 0u ? 0u : uint(findLSB(mine));
            uint e = base + c * CHUNK + lane % CHUNK;
            bool keep = false;
            if (mine != 0u && lane < per_pass * CHUNK && e >= start && e < end) {
                ++work_refs;
                // (With the copies only the home flag needs the entry itself: without the influence cache.)
                uint v = (home_only || !entry_copied(lod)) ? entry_value_of(e, lod) : 0u;
                vec4 p = entry_pos_h_of(e, v & ~HOME_FLAG, lod);
                keep = (!home_only || (v & HOME_FLAG) != 0u) && p.w > 0.0 && support_meets_capsule(p);
                if (!home_only) {
                    if (lod) keep = keep && lod_counts_here(p, corner, visited);
                    else keep = keep && all(equal(kc, max(node_coords(tree, p.xyz - p.w, level), box_lo_c)));
                }
            }
            // The pass's kept bits, chunk by chunk, at their chunks' places.
            uvec4 b = subgroupBallot(keep);
            [[unroll]] for (uint i = 0u; i < 8u; ++i) {
                if (i < per_pass && live != 0u) {
                    uint ci = uint(findLSB(live));
                    live &= live - 1u;
                    uint bits = ((i < 4u ? b.x : b.y) >> ((i % 4u) * CHUNK)) & 0xFFu;
                    if (ci < 4u) kept.x |= bits << (ci * CHUNK); else kept.y |= bits << ((ci - 4u) * CHUNK);
                }
            }
        } while (live != 0u && ++guard < round_chunks);
        // The kept particles, one per iteration, the same texel in every invocation.
        guard = 0u;
        if ((kept.x | kept.y) != 0u) do {
            ++cost;
            bool low = kept.x != 0u;
            uint bits = low ? kept.x : kept.y;
            uint e = base + (low ? 0u : 32u) + uint(findLSB(bits));
            bits &= bits - 1u;
            kept = low ? uvec2(bits, kept.y) : uvec2(0u, bits);
            bool copy = entry_copied(lod);
            uint j = copy ? 0u : entry_value_of(e, lod) & ~HOME_FLAG;
            vec4 p = entry_pos_h_of(e, j, lod);
            vec2 qv = copy ? texelFetch(entry_value, int(e)).xy
                    : lod ? vec2(texelFetch(lod_value, int(j)).x, interpolant == 1u ? texelFetch(lod_volume, int(j)).x : 0.0)
                          : vec2(texelFetch(value, int(j)).x, interpolant == 1u ? texelFetch(volume, int(j)).x : 0.0);
            float q = qv.x;
            float m = lod ? texelFetch(lod_count, int(j)).x : 1.0;   // a LOD particle's weight counts its multiplicity
            // The particle's factors: its value and weight with the kernel's
            // norm and 1 / h^3 folded in (once per particle, not per sample).
            float inv_h = 1.0 / p.w;
            float inv_h2 = inv_h * inv_h;
            float norm = kernel_norm(KERNEL) * inv_h * inv_h * inv_h;
            // Shepard: sum m q W / sum m W; SPH: sum V q W (V of a LOD particle is already a sum).
            float vq = interpolant == 1u ? q * qv.y : q * m;
            float fa = vq * norm, fb = m * norm;
            vec3 rel = p.xyz - ray_origin;
            // The slices it can reach: |t_s - t_p| < h on some ray, where t_p
            // lies within |rel| * chord of its distance along the axis and
            // |rel| < cap_tb + cap_r + h (it meets the capsule). The others
            // are skipped by a uniform branch (lavapipe runs it masked, at
            // no measurable cost; a GPU skips it).
            float along = dot(rel, cap_dir);
            float reach_t = fma(p.w, reach_per_h, reach_base);
            uint reach = 0u;
            [[unroll]] for (uint s = 0u; s < SLICES; ++s) reach |= abs(ts[s] - along) < reach_t ? 1u << s : 0u;
            uint lane_reach = 0u;
            [[unroll]] for (uint r = 0u; r < RAYS_PER_LANE; ++r) lane_reach |= reach << (r * SLICES);
            work_tests += uint(bitCount(live_bits & lane_reach));
            work_kernels += uint(bitCount(reach)) * RAYS_PER_LANE;
            [[unroll]] for (uint r = 0u; r < RAYS_PER_LANE; ++r) {
                vec3 rel_r = ORTHO ? rel - ray_offs[r] : rel;
                float tp = dot(rel_r, ray_dirs[r]);
                vec3 off = rel_r - tp * ray_dirs[r];
                float b2 = dot(off, off);
                [[unroll]] for (uint s = 0u; s < SLICES; ++s) {
                    uint i = r * SLICES + s;
                    if (((reach >> s) & 1u) != 0u) {
                        float dt = t_live[i] - tp;
                        // (kernel_shape_u: the cubic spline's inner piece
                        // in u = q^2, four operations fewer.)
                        float us = (dt * dt + b2) * inv_h2;
                        float wk = kernel_shape_u(KERNEL, min(us, 1.0));
                        acc_num[i] += fa * wk;
                        acc_den[i] += fb * wk;
                        work_useful += us < 1.0 ? 1u : 0u;
                    }
                }
            }
        } while ((kept.x | kept.y) != 0u && ++guard < 64u);
    }
    if (r < rounds) mid_paused = true;
    lists_cost += cost;
    return cost;
}

// Whether the sub-box spans at most 2 nodes per axis at the target level
// (the node cache holds the nodes of its 8 corners).
bool box_fits(out ivec3 clo, out ivec3 chi) {
    clo = node_coords(tree, box_lo, target_level);
    chi = node_coords(tree, box_hi, target_level);
    return all(lessThanEqual(chi - clo, ivec3(1)));
}

// The box's distinct corners (bit c: corner c, see box_corner) at the level
// of its node coordinates clo..chi: along an axis the box lies in one node or
// two, so corners differing only along an axis of one node are the same.
uint distinct_corners(ivec3 clo, ivec3 chi) {
    uvec3 split = uvec3(notEqual(chi, clo));
    uint split_bits = split.x << 2u | split.y << 1u | split.z;
    uint corners = 0u;
    [[unroll]] for (uint c = 0u; c < 8u; ++c) if ((c & ~split_bits) == 0u) corners |= 1u << c;
    return corners;
}

// The error tolerance (TcParams.tolerance): whether every LOD particle the
// sub-box's corner nodes at the target level list stands for values within
// the allowed range and comes from a node filled at least as much as allowed.
// A Shepard-normalised sample is a convex combination of the values in its
// reach, so the first bounds how far LOD moves a sample's value; the second
// keeps LOD off nodes the free surface cuts, whose one particle would spread
// over their empty part; the corner nodes themselves must be as full, or a
// full neighbour's particle would spread over their empty part. Walks the
// corners as gather_influence does; a box that spans more than 2 nodes per
// axis, a corner in no node of the level, or a list empty or longer than
// 64, fails.
// `cost`: the loop iterations spent.
bool lod_within_tolerance(TcParams cfg, inout uint cost) {
    ivec3 clo, chi;
    if (!box_fits(clo, chi)) return false;
    uint todo = distinct_corners(clo, chi);
    bool ok = true;
    uint depth = leaf_depth;
    uint guard = 0u;
    // The values every LOD particle in reach stands for, together: an exact
    // and a LOD sample are both convex combinations of values within it.
    vec2 reach_range = vec2(3.0e38, -3.0e38);
    do {
        ++cost;
        uint corner = uint(findLSB(todo));
        todo &= todo - 1u;
        uvec3 mc = uvec3(node_coords(tree, box_corner(corner), depth));
        build_key_stack(mc, depth);
        uint steps = 2u;
        uint node = walk_key_stack(interest, mc, target_level, depth, steps);
        cost += steps;
        ok = ok && node != NONE;
        OctreeNode n = octree_node(node == NONE ? 0u : node);
        // The sampled region itself: a node of the level (not an empty cell),
        // filled as much as allowed (a LOD particle of a full neighbour would
        // spread over its empty part).
        bool here = n.level == target_level && n.first_child != NONE;
        ok = ok && here && texelFetch(lod_fill, int(here ? (n.first_child - 1u) / 8u : 0u)).y >= cfg.tolerance.y;
        // A node with no LOD particle listed has nothing to stand for what
        // lies below it: the level would drop the finer particles in reach.
        uint count = n.level == target_level ? n.lod_count : 0u;
        ok = ok && count > 0u && count <= 64u;
        count = min(count, 64u);
        for (uint i = 0u; i < count; ++i) {
            uint j = texelFetch(lod_entry_values, int(n.lod_start + i)).x & ~HOME_FLAG;
            vec2 range = texelFetch(lod_range, int(j)).xy;
            float fill = texelFetch(lod_fill, int(j)).x;
            reach_range = vec2(min(reach_range.x, range.x), max(reach_range.y, range.y));
            ok = ok && fill >= cfg.tolerance.y;
        }
        cost += count;
    } while (todo != 0u && ++guard < 8u);
    return ok && reach_range.y - reach_range.x <= cfg.tolerance.x;
}

// The slab's gather over one sub-box, with the influence cache (uniform
// control flow). Work items, one per iteration (a do-while: no extra body):
// the node of each distinct corner of the box (walked to on the corner's key
// stack), its LOD list where it is a LOD node, then its ancestors down to the
// coarsest level holding particles. A node reached again from a later corner
// counts only from the first corner whose cell of its level it holds.
// Returns the loop iterations; `refs` the references its lists hold.
uint gather_influence(ivec3 clo, ivec3 chi, out uint refs, inout uint cn[8]) {
    uint cost = 0u;
    refs = 0u;
    uint corners = distinct_corners(clo, chi);
    uint todo = corners;
    uint chain = NONE, pending_lod = NONE;
    uint corner = 0u, corner_node = NONE, visited = 0u;
    uint depth = leaf_depth;
    do {
        ++cost;
        bool take_lod = pending_lod != NONE;
        bool take_chain = !take_lod && chain != NONE;
        bool take_corner = !take_lod && !take_chain;
        if (take_corner) {
            corner = uint(findLSB(todo));
            todo &= todo - 1u;
            uvec3 mc = uvec3(node_coords(tree, box_corner(corner), depth));
            build_key_stack(mc, depth);
            uint steps = 2u;   // the stack's rounds
            // From the node of interest, or from the root (the descent along
            // the stack) on the packet's first slab or when a walk failed.
            uint node = walk_key_stack(interest, mc, target_level, depth, steps);
            if (node == NONE) {   // not even from the root: only a corrupt tree
                if (subgroupElect()) atomicAdd(flags.walk_exceeded, 1u);
                node = 0u;
            }
            cost += steps;
            corner_node = node;
            if (corner == uint(findLSB(corners))) interest = node;   // the first corner's node leads the next walks
            if (corner == 0u) cn[0] = node; if (corner == 1u) cn[1] = node; if (corner == 2u) cn[2] = node; if (corner == 3u) cn[3] = node;
            if (corner == 4u) cn[4] = node; if (corner == 5u) cn[5] = node; if (corner == 6u) cn[6] = node; if (corner == 7u) cn[7] = node;
        }
        uint node = take_lod ? pending_lod : take_chain ? chain : corner_node;
        OctreeNode n = octree_node(node);
        bool lod_list = LEVEL_OF_DETAIL && take_lod;
        bool lod_node = LEVEL_OF_DETAIL && n.level == target_level && target_level < depth;
        if (take_corner && n.level == target_level) visited |= 1u << corner;
        // What comes after this item: the corner node's LOD list, then the ancestors.
        pending_lod = (take_corner && lod_node && n.lod_count > 0u) ? node : NONE;
        chain = take_lod ? chain : ((n.level > coarsest_home && n.parent != NONE) ? n.parent : NONE);
        // A node of level L already reached from an earlier corner holding the same cell of L.
        bool again = false;
        ivec3 own = key_coords(n.key);
        [[unroll]] for (uint c = 0u; c < 8u; ++c)
            if (c < corner && ((corners >> c) & 1u) != 0u && all(equal(node_coords(tree, box_corner(c), n.level), own))) again = true;
        uint count = again ? 0u : (lod_list ? n.lod_count : n.own_count);
        refs += count;
        // Two call sites, each with its list kind a constant: on a driver that
        // runs both sides of a branch, the other one then reads nothing.
        cost += gather_list(n.own_start, lod_list ? 0u : count, false, false, n.level, own, corner, visited);
        if (LEVEL_OF_DETAIL) cost += gather_list(n.lod_start, lod_list ? count : 0u, true, false, n.level, own, corner, visited);
    } while (todo != 0u || chain != NONE || pending_lod != NONE);
    work_fills += 1u;
    return cost;
}

// The slab's gather over one sub-box without the influence cache: the home
// lists of every node, at every level that holds particles, whose home
// particles can reach the box (half a node edge past it; a LOD particle a
// whole edge), each node found by a walk on its cell's key stack.
uint gather_home_lists(out uint refs) {
    uint cost = 0u;
    refs = 0u;
    uint depth = leaf_depth;
    uint level = target_level;
    uint item = 0u;
    // Items: (level from target down to the coarsest home level) x cells in reach x (own, LOD at the target level).
    ivec3 lo_c = ivec3(0), span = ivec3(0);
    uint cells = 0u, lists = 1u;
    bool start_level = true;
    do {
        ++cost;
        if (start_level) {
            float e = level_edge(tree, level);
            bool lod_level = LEVEL_OF_DETAIL && level == target_level && target_level < depth;
            float reach = lod_level ? e : 0.5 * e;
            lo_c = node_coords(tree, box_lo - reach, level);
            span = node_coords(tree, box_hi + reach, level) - lo_c + 1;
            lists = lod_level ? 2u : 1u;
            cells = uint(span.x * span.y * span.z) * lists;
            item = 0u;
            start_level = false;
        }
        uint cell = item / lists;
        bool lod_list = (item % lists) == 1u;
        ivec3 c = lo_c + ivec3(int(cell) % span.x, (int(cell) / span.x) % span.y, int(cell) / (span.x * span.y));
        vec3 centre = tree.origin_edge.xyz + (vec3(c) + 0.5) * level_edge(tree, level);
        uvec3 mc = uvec3(node_coords(tree, centre, depth));
        build_key_stack(mc, depth);
        uint steps = 0u;
        uint node = walk_key_stack(interest, mc, level, depth, steps);
        cost += steps;
        OctreeNode n = octree_node(node);
        bool present = n.level == level;
        uint count = present ? (lod_list ? n.lod_count : n.own_count) : 0u;
        refs += count;
        cost += gather_list(n.own_start, lod_list ? 0u : count, false, true, level, c, 0u, 0u);
        if (LEVEL_OF_DETAIL) cost += gather_list(n.lod_start, lod_list ? count : 0u, true, true, level, c, 0u, 0u);
        ++item;
        if (item >= cells) {
            start_level = true;
            if (level <= coarsest_home) break;
            --level;
        }
    } while (true);
    work_fills += 1u;
    return cost;
}

// Ray r of this invocation (r uniform over the subgroup): a select, not an
// indexed private array (which a CPU driver keeps in scratch memory).
vec3 ray_dir_at(uint r) {
    vec3 d = ray_dirs[0];
    [[unroll]] for (uint i = 1u; i < RAYS_PER_LANE; ++i) if (r == i) d = ray_dirs[i];
    return d;
}
// Whether x lies in a sort-last rank's half-open box (TcParams.segment_*).
bool in_segment(TcParams cfg, vec3 x) {
    return all(greaterThanEqual(x, cfg.segment_lo.xyz)) && all(lessThan(x, cfg.segment_hi.xyz));
}

vec3 ray_off_at(uint r) {
    vec3 o = ray_offs[0];
    [[unroll]] for (uint i = 1u; i < RAYS_PER_LANE; ++i) if (r == i) o = ray_offs[i];
    return o;
}
// The samples of this invocation's ray r: bits r * SLICES .. r * SLICES + SLICES - 1.
uint ray_samples(uint r) { return ((1u << SLICES) - 1u) << (r * SLICES); }
// Slice s of every ray of this invocation.
uint slice_samples(uint s) {
    uint bits = 0u;
    [[unroll]] for (uint r = 0u; r < RAYS_PER_LANE; ++r) bits |= 1u << (r * SLICES + s);
    return bits;
}

// The subgroup's box of the samples t_a..t_b of the rays through its pixel
// rectangle (the four corner rays `d`, whose points bound every ray's up to
// the sphere's bulge, padded) or, for one ray of the subgroup (`sub_ray` <
// size * RAYS_PER_LANE: invocation sub_ray % size, its ray sub_ray / size),
// of that ray alone.
vec3 corner_dir0, corner_dir1, corner_dir2, corner_dir3;   // the subgroup's corner rays
vec3 corner_off0, corner_off1, corner_off2, corner_off3;   // and their origins' offsets (orthographic)
void sub_box(float t_a, float t_b, float bulge, uint sub_ray) {
    vec3 lo, hi;
    if (sub_ray < gl_SubgroupSize * RAYS_PER_LANE) {
        vec3 dl = subgroupBroadcast(ray_dir_at(sub_ray / gl_SubgroupSize), sub_ray % gl_SubgroupSize);
        vec3 ol = ORTHO ? subgroupBroadcast(ray_off_at(sub_ray / gl_SubgroupSize), sub_ray % gl_SubgroupSize) : vec3(0.0);
        vec3 a = ray_origin + ol + t_a * dl, b = ray_origin + ol + t_b * dl;
        lo = min(a, b); hi = max(a, b);
        cap_dir = dl;
        cap_off = ol;
        cap_r = 0.0;
    } else {
        vec3 a0 = ray_origin + corner_off0 + t_a * corner_dir0, b0 = ray_origin + corner_off0 + t_b * corner_dir0;
        vec3 a1 = ray_origin + corner_off1 + t_a * corner_dir1, b1 = ray_origin + corner_off1 + t_b * corner_dir1;
        vec3 a2 = ray_origin + corner_off2 + t_a * corner_dir2, b2 = ray_origin + corner_off2 + t_b * corner_dir2;
        vec3 a3 = ray_origin + corner_off3 + t_a * corner_dir3, b3 = ray_origin + corner_off3 + t_b * corner_dir3;
        lo = min(min(min(a0, b0), min(a1, b1)), min(min(a2, b2), min(a3, b3)));
        hi = max(max(max(a0, b0), max(a1, b1)), max(max(a2, b2), max(a3, b3)));
        lo -= vec3(t_b * bulge); hi += vec3(t_b * bulge);
        cap_dir = cone_dir;
        cap_off = rect_centre;
        cap_r = ORTHO ? rect_radius : abs(t_b) * cone_chord;
    }
    // f32 rounding of the samples' positions.
    float eps = 4.0e-7 * (length(ray_origin) + rect_radius + abs(t_b)) + 1.0e-30;
    box_lo = lo - eps;
    box_hi = hi + eps;
    cap_ta = t_a; cap_tb = t_b;
    cap_r = cap_r * (1.0 + 1.0e-5) + 4.0 * eps;
    // Every ray of the sub-box lies within `chord` of cap_dir, so t_p of a
    // particle at rel differs from dot(rel, cap_dir) by at most |rel| * chord;
    // padded for f32 rounding by a thousandth of the slab's slice spacing.
    float chord = (sub_ray < gl_SubgroupSize * RAYS_PER_LANE ? 0.0 : cone_chord) * (1.0 + 1.0e-5) + 2.0e-6;
    reach_per_h = 1.0 + chord;
    reach_base = (abs(t_b) + cap_r) * chord + 4.0 * eps + 1.0e-3 * slice_step;
}

// Adaptive spacing: the error a slab spaced m (2 or 4) steps apart is taken
// to add to a ray.
// - A ray inside the fluid in this slab and the one before: about (m - 1) / 2
//   x m changes per step (the next slab's, from this one's), held to
//   SPACING_CAUTION x (m / 2)^2 times that: for m = 2, 4 times the estimate,
//   as measured; spacing 4's error grows faster than the estimate's first
//   order, so 16 times.
// - A ray not inside, which has seen no change: a surface met inside the
//   slab, where a sample held for m steps errs about (m - 1) / 2 steps of the
//   most a step adds (q_max).
const float SPACING_CAUTION = 4.0;
float spacing_error(uint m, bool inside_both, float per_step, float q_max) {
    float fm = float(m);
    return inside_both ? SPACING_CAUTION * 0.25 * fm * fm * (0.5 * (fm - 1.0) * fm) * per_step
                       : 0.5 * (fm - 1.0) * q_max;
}

void main() {
    tree = tree_block;
    RenderParams p = params;
    TcParams cfg = tc;
    const uint mode = MODE;
    uint stride = cfg.mode.y;
    uint border = (SLAB_EDGE - stride) / 2u;
    uint lid = gl_LocalInvocationIndex;
    uint lane = gl_SubgroupInvocationID;
    uint size = gl_SubgroupSize;
    // The subgroup's rays are a block of the packet as near square as its
    // ray count allows (8: 4x2, 16: 4x4, 32: 8x4, 64: 8x8): its slab box, and
    // so the particles whose support meets it, is smallest for a compact
    // block. An invocation's ray r is ray r * size + lane of its subgroup's
    // block (row major), so each of its rays lies in its own band of the block.
    // `ray[r]` is the pixel's index in the packet (row major).
    uint sub_rays = size * RAYS_PER_LANE;
    uint block_w = min(SLAB_EDGE, 1u << ((uint(findMSB(sub_rays)) + 1u) / 2u));
    uint block_h = max(sub_rays / block_w, 1u);
    bool blocks = sub_rays < RAYS && SLAB_EDGE % block_w == 0u && SLAB_EDGE % block_h == 0u;
    uint sg = lid / size, sl = lid % size, blocks_x = SLAB_EDGE / block_w;
    uint invocations = RAYS / RAYS_PER_LANE;
    // Pass 0 runs every packet (a 2-D grid of workgroups); pass p > 0 the
    // packets that pass p - 1 left unfinished, one workgroup each.
    uint packet_count = pc.packets_x * ((p.image.y + stride - 1u) / stride);
    // (Pass 0 runs the rectangle of packets raycast/packet_rect.comp chose,
    // from the corner its entry, the last of `unfinished`, names.)
    uint rect = pc.pass == 0u ? unfinished[uint(unfinished.length()) - 1u].w : 0u;
    uint packet = pc.pass == 0u ? (gl_WorkGroupID.y + (rect >> 16u)) * pc.packets_x + gl_WorkGroupID.x + (rect & 0xFFFFu)
                                : active_packets[((pc.pass - 1u) & 1u) * packet_count + gl_WorkGroupID.x];
    uvec2 packet_xy = uvec2(packet % pc.packets_x, packet / pc.packets_x);
    leaf_depth = tree.depth.x;
    interpolant = INTERPOLANT;
    float step = p.up.w;
    ray_origin = p.eye.xyz;
    rect_centre = vec3(0.0); rect_radius = 0.0; cap_off = vec3(0.0);
    Bounds b = bounds;
    coarsest_home = home_level(tree, b.lo.w);

    // Per ray of this invocation: its place in the packet and the image, its
    // direction, its samples' range, its colour and (iso, mixed) its previous sample.
    uvec2 local[RAYS_PER_LANE];
    uint ray[RAYS_PER_LANE];
    uvec2 pixel[RAYS_PER_LANE];
    bool in_image[RAYS_PER_LANE], writes[RAYS_PER_LANE], hits[RAYS_PER_LANE], done[RAYS_PER_LANE];
    int k0[RAYS_PER_LANE], k1[RAYS_PER_LANE];
    vec4 acc[RAYS_PER_LANE];
    // Adaptive spacing: the error spent so far (kept as a half float, so a
    // ray resumed by a later pass decides as one that was not), and this
    // slab's sum of the changes between its samples' contributions.
    float err_spent[RAYS_PER_LANE];
    float slab_change[RAYS_PER_LANE];
    bool inside[RAYS_PER_LANE], was_inside[RAYS_PER_LANE];
    float prev_value[RAYS_PER_LANE];
    bool prev_covered[RAYS_PER_LANE];
    uvec4 state0 = uvec4(0u, NONE, 1u, 0u);   // ray 0's saved state: the subgroup's (uniform) part
    [[unroll]] for (uint r = 0u; r < RAYS_PER_LANE; ++r) {
        uint j = r * size + sl;
        uint at = r * invocations + lid;
        local[r] = blocks ? uvec2((sg % blocks_x) * block_w + j % block_w, (sg / blocks_x) * block_h + j / block_w)
                          : uvec2(at % SLAB_EDGE, at / SLAB_EDGE);
        ray[r] = local[r].y * SLAB_EDGE + local[r].x;
        ivec2 pixel_i = ivec2(packet_xy * stride + local[r]) - int(border);
        in_image[r] = pixel_i.x >= 0 && pixel_i.y >= 0 && pixel_i.x < int(p.image.x) && pixel_i.y < int(p.image.y);
        writes[r] = in_image[r] && local[r].x >= border && local[r].y >= border && local[r].x < border + stride && local[r].y < border + stride;
        pixel[r] = uvec2(clamp(pixel_i, ivec2(0), ivec2(p.image.xy) - 1));
        // (An identity shuffle: the ray's direction is computed here once; the
        // compiler would otherwise recompute it, three divisions, per particle.)
        ray_dirs[r] = subgroupShuffle(camera_ray(p, pixel[r]), gl_SubgroupInvocationID);
        ray_offs[r] = ORTHO ? camera_origin(p, pixel[r]) - ray_origin : vec3(0.0);
        float t_enter, t_exit;
        hits[r] = in_image[r] && b.count.x > 0u && ray_box(ray_origin + ray_offs[r], ray_dirs[r], b.lo.xyz, b.hi.xyz, t_enter, t_exit);
        k0[r] = hits[r] ? int(ceil(t_enter / step)) : 0x7fffffff;
        k1[r] = hits[r] ? int(floor(t_exit / step)) : -1;
        float limit = ray_limit[pc.limit_per_pixel != 0u ? pixel[r].y * p.image.x + pixel[r].x : 0u];
        if (hits[r] && limit <= t_exit) k1[r] = min(k1[r], int(ceil(limit / step)) - 1);
        if (hits[r] && cfg.segment_lo.w != 0.0) {
            // A sort-last rank casts only the samples inside its half-open
            // box: the box's span along the ray, one step of margin for f32
            // rounding, then each end moved in to the first sample inside
            // (the same test on every rank, so each sample is cast once).
            vec3 o = ray_origin + ray_offs[r];
            float te, tx;
            if (ray_box(o, ray_dirs[r], cfg.segment_lo.xyz, cfg.segment_hi.xyz, te, tx)) {
                int s0 = max(k0[r], int(ceil(te / step)) - 1);
                int s1 = min(k1[r], int(floor(tx / step)) + 1);
                for (uint i = 0u; i < 3u && s0 <= s1 && !in_segment(cfg, o + (float(s0) * step) * ray_dirs[r]); ++i) ++s0;
                for (uint i = 0u; i < 3u && s1 >= s0 && !in_segment(cfg, o + (float(s1) * step) * ray_dirs[r]); ++i) --s1;
                k0[r] = s0;
                k1[r] = s1;
            } else {
                k1[r] = k0[r] - 1;
            }
        }
        if (hits[r] && k1[r] - k0[r] + 1 > int(p.limits.x)) {
            if (pc.pass == 0u) atomicAdd(flags.ray_steps_exceeded, 1u);
            k1[r] = k0[r] + int(p.limits.x) - 1;
        }
        uvec4 state = pc.pass == 0u ? uvec4(0u, NONE, 1u, 0u) : tc_rays[packet * RAYS + ray[r]];
        if (r == 0u) state0 = state;
        // (A segment's pass 0 starts from the opacity its ray brought: the image holds it.)
        bool fresh = pc.pass == 0u && cfg.segment_hi.w == 0.0;
        acc[r] = (fresh || !writes[r]) ? vec4(0.0) : image[pixel[r].y * p.image.x + pixel[r].x];
        done[r] = !hits[r] || k1[r] < k0[r] || ray_opaque(acc[r]) || (state.z & 1u) == 0u;
        // Iso and mixed modes: the previous sample's value along this ray (for the
        // crossing and the gradient along the ray), kept between passes.
        prev_value[r] = uintBitsToFloat(state.w);
        prev_covered[r] = (state.z & 2u) != 0u;
        inside[r] = (state.z & 32u) != 0u;   // the last slab's (adaptive spacing)
        // Adaptive spacing (DVR): the error this ray's coarse slabs spent, kept between passes.
        err_spent[r] = mode == 0u ? unpackHalf2x16(state.z >> 16u).x : 0.0;
    }
    // The current slab's sample spacing in steps (1, 2 or 4), kept between passes.
    uint next_spacing = mode == 0u ? 1u << ((state0.z >> 3u) & 3u) : 1u;
    // (A slab of one slice sees no change to estimate from: every step. SPH's
    // interpolant, without normalisation, ramps over a whole support at a
    // free surface, and the estimate left 3.5 % of free-surface-sph's
    // covered pixels off by more than 3 % (STABILITY.md): every step there.)
    bool adaptive = mode == 0u && cfg.tolerance.w > 0.0 && SLICES > 1u && INTERPOLANT == 0u;
    // The most one step adds to a ray (tc_params), for spacing_error.
    float q_max = uintBitsToFloat(cfg.mode.w);
    // A ray's first slab: it has not met the fluid, so the prior of a ray
    // not inside alone decides (the slab loop's rule, below).
    if (adaptive && pc.pass == 0u)
        next_spacing = spacing_error(4u, false, 0.0, q_max) <= cfg.tolerance.w ? 4u
                     : spacing_error(2u, false, 0.0, q_max) <= cfg.tolerance.w ? 2u : 1u;
    // A subgroup none of whose rays meets the particles' bounds has nothing to
    // do in DVR (which never waits for another subgroup): the frame's start
    // cleared its pixels and left its rays' state finished. Far cameras leave
    // most packets so.
    bool any_hit = false;
    [[unroll]] for (uint r = 0u; r < RAYS_PER_LANE; ++r) any_hit = any_hit || hits[r];
    if (mode == 0u && pc.pass == 0u && !subgroupAny(any_hit)) return;
    interest = state0.y;
    // DVR keeps its slot in TcPartial where iso and mixed keep the previous sample.
    my_slot = (mode == 0u && pc.pass > 0u) ? state0.w - 1u : NONE;
    bool resume_mid = mode == 0u && pc.pass > 0u && (state0.z & 4u) != 0u;
    mid_paused = false;
    // A slab may pause where this subgroup has a slot or one is left (read
    // once per pass; a race for the last slots is settled when one is taken).
    may_pause = mode == 0u && (my_slot != NONE || partial[0] < partial_slots());
    skip_rounds = 0u;
    if (resume_mid) {
        uint at = partial_at();
        skip_rounds = partial[at];
        [[unroll]] for (uint i = 0u; i < LANE_SAMPLES; ++i) {
            acc_num[i] = uintBitsToFloat(partial[at + 1u + i]);
            acc_den[i] = uintBitsToFloat(partial[at + 1u + LANE_SAMPLES + i]);
        }
    }

    // The subgroup's pixel rectangle, its four corner rays and the bulge of
    // the sphere their points at distance t span (second order in the angle).
    ivec2 own_lo = ivec2(0x7fffffff), own_hi = ivec2(-1);
    [[unroll]] for (uint r = 0u; r < RAYS_PER_LANE; ++r) {
        if (in_image[r]) { own_lo = min(own_lo, ivec2(pixel[r])); own_hi = max(own_hi, ivec2(pixel[r])); }
    }
    ivec2 rect_lo = subgroupMin(own_lo);
    ivec2 rect_hi = subgroupMax(own_hi);
    bool subgroup_in_image = rect_lo.x <= rect_hi.x;
    rect_lo = subgroup_in_image ? rect_lo : ivec2(0); rect_hi = subgroup_in_image ? rect_hi : ivec2(0);
    corner_dir0 = camera_ray(p, uvec2(rect_lo));
    corner_dir1 = camera_ray(p, uvec2(rect_hi.x, rect_lo.y));
    corner_dir2 = camera_ray(p, uvec2(rect_lo.x, rect_hi.y));
    corner_dir3 = camera_ray(p, uvec2(rect_hi));
    vec2 span_tan = 2.0 * p.eye.w * vec2(p.right.w, 1.0) * vec2(rect_hi - rect_lo + 1) / vec2(p.image.xy);
    // (Parallel rays: the corners' points bound every ray's exactly.)
    float bulge = ORTHO ? 0.0 : 2.0 * dot(span_tan, span_tan);
    if (ORTHO) {
        corner_off0 = camera_origin(p, uvec2(rect_lo)) - ray_origin;
        corner_off1 = camera_origin(p, uvec2(rect_hi.x, rect_lo.y)) - ray_origin;
        corner_off2 = camera_origin(p, uvec2(rect_lo.x, rect_hi.y)) - ray_origin;
        corner_off3 = camera_origin(p, uvec2(rect_hi)) - ray_origin;
        rect_centre = 0.25 * (corner_off0 + corner_off1 + corner_off2 + corner_off3);
        rect_radius = max(max(length(corner_off0 - rect_centre), length(corner_off1 - rect_centre)),
                          max(length(corner_off2 - rect_centre), length(corner_off3 - rect_centre)));
    } else {
        corner_off0 = vec3(0.0); corner_off1 = vec3(0.0); corner_off2 = vec3(0.0); corner_off3 = vec3(0.0);
    }
    cone_dir = normalize(corner_dir0 + corner_dir1 + corner_dir2 + corner_dir3);
    cone_chord = max(max(length(corner_dir0 - cone_dir), length(corner_dir1 - cone_dir)),
                     max(length(corner_dir2 - cone_dir), length(corner_dir3 - cone_dir)));

    // Where the subgroup (DVR) or the packet (iso, mixed) starts and ends: the
    // first and last sample any of its rays needs. In iso and mixed modes a
    // ray keeps sampling after its own early termination while the packet
    // runs (its neighbours' gradients read its samples).
    int own_first = 0x7fffffff, own_last = -1;
    [[unroll]] for (uint r = 0u; r < RAYS_PER_LANE; ++r) {
        bool sampling = mode == 0u ? !done[r] : (hits[r] && k1[r] >= k0[r] && (state0.z & 1u) != 0u);
        if (sampling) { own_first = min(own_first, k0[r]); own_last = max(own_last, k1[r]); }
    }
    int k_first = subgroupMin(own_first);
    int k_last = subgroupMax(own_last);
    if (mode != 0u) {
        if (lid == 0u) { exchange_clear_all(); packet_unfinished = 0u; }
        packet_barrier();
        if (subgroupElect()) {
            atomicMin(exchange[2u * X_WORDS + X_SKIP], uint(k_first));
            atomicMax(exchange[2u * X_WORDS + X_COST], uint(k_last + 1));
        }
        packet_barrier();
        k_first = int(exchange[2u * X_WORDS + X_SKIP]);
        k_last = int(exchange[2u * X_WORDS + X_COST]) - 1;
        packet_barrier();
        if (lid == 0u) { exchange_clear(2u); }
    }
    uint k = pc.pass == 0u ? uint(max(k_first == 0x7fffffff ? 0 : k_first, 0)) : state0.x;
    uint k_end = k_last < 0 ? 0u : uint(k_last);
    bool started = k_first != 0x7fffffff;
    uint spent = 0u;    // loop iterations spent in this pass (uniform over the subgroup, or the packet)
    bool finished = !started;
    uint cn[8] = uint[8](NONE, NONE, NONE, NONE, NONE, NONE, NONE, NONE);

    for (uint iteration = 0u; started; ++iteration) {
        // Whether to go on: in DVR the subgroup decides alone; in iso and
        // mixed modes the packet, from what every subgroup published.
        bool stop;
        uint cost = 0u;
        if (mode == 0u) {
            bool idle = true;
            [[unroll]] for (uint r = 0u; r < RAYS_PER_LANE; ++r) idle = idle && (!writes[r] || done[r] || int(k) > k1[r]);
            stop = subgroupAll(idle) || k > k_end;
        } else {
            uint at = iteration % 3u;
            stop = iteration > 0u && exchange[at * X_WORDS + X_STOP] != 0u;
            stop = stop || k > k_end;
            if (lid == 0u) exchange_clear((iteration + 2u) % 3u);
        }
        if (stop) { finished = true; break; }
        if (iteration >= p.limits.x) { if (subgroupElect()) atomicAdd(flags.slab_loop_exceeded, 1u); finished = true; break; }
        if (spent >= pc.budget) break;   // resumed by the next pass

        uint lane_cost = 16u;   // this slab's loop iterations (a bound)
        // Section 4.3: the level whose node edge matches the slab's footprint,
        // taken as the packet's nominal width at the slab's distance (SLAB_EDGE
        // rays t * pixel apart) or its depth, whichever is larger: it depends
        // on the distance only, so neighbouring packets pick the same level.
        target_level = leaf_depth;
        if (LEVEL_OF_DETAIL) {
            float depth_t = ORTHO ? 1.0 : (float(k) + 0.5 * float(SLICES)) * step;   // (orthographic: lod.w is the rays' spacing)
            float footprint = max(float(SLAB_EDGE) * depth_t * cfg.lod.w, float(SLICES) * step);
            float want = footprint * exp2(cfg.lod.x);
            while (target_level > 0u && level_edge(tree, target_level) < want) --target_level;
        }

        // This invocation's samples of the slab.
        uint own_live = 0u;
        // Its samples lie `gap` steps apart (1 but where adaptive spacing took more).
        uint gap = next_spacing;
        // A sample standing for `gap` steps sits at their middle (midpoint
        // rule): held at the first of them it would lead its steps by half a
        // gap, and since only slabs inside the fluid are spaced, every exit
        // would be overestimated (a bias of first order in the step).
        float mid = 0.5 * float(gap - 1u);
        [[unroll]] for (uint s = 0u; s < SLICES; ++s) ts[s] = (float(k + gap * s) + mid) * step;
        slice_step = float(gap) * step;
        [[unroll]] for (uint r = 0u; r < RAYS_PER_LANE; ++r) {
            [[unroll]] for (uint s = 0u; s < SLICES; ++s) {
                uint i = r * SLICES + s;
                // (A slab paused in the previous pass goes on from its partial sums.)
                acc_num[i] = resume_mid ? acc_num[i] : 0.0;
                acc_den[i] = resume_mid ? acc_den[i] : 0.0;
                bool live = (mode == 0u ? !done[r] : hits[r]) && int(k + gap * s) >= k0[r] && int(k + gap * s) <= k1[r];
                if (live) own_live |= 1u << i;
            }
        }
        slab_round = 0u; lists_cost = 0u;
        skip_rounds = resume_mid ? skip_rounds : 0u;
        pass_spent = spent + lane_cost;
        if (!resume_mid) work_samples += bitCount(own_live);
        // (A slab resumed mid-way was counted in the pass that began it.)
        bool resumed = resume_mid;
        resume_mid = false;

        // Field reconstruction over sub-boxes: the subgroup's whole slab when
        // it fits the node cache; otherwise, or without the node cache, each
        // ray's, and each sample's alone without the slab cache or where even
        // a ray's does not fit. A do-while, so the common case runs one body.
        box_lo = vec3(0.0); box_hi = vec3(0.0);
        sub_box(ts[0], ts[SLICES - 1u], bulge, 0xFFFFFFFFu);
        // The error tolerance: a finer level, down to the leaves, where the
        // level's LOD particles would add more error than it allows.
        if (LEVEL_OF_DETAIL && cfg.tolerance.z != 0.0) {
            uint refine = 0u;
            while (target_level < leaf_depth && !lod_within_tolerance(cfg, lane_cost) && ++refine < 32u) ++target_level;
        }
        // Reported: a coarser level is an approximation (STABILITY.md gives its error).
        if (LEVEL_OF_DETAIL && target_level < leaf_depth && subgroup_in_image && !resumed && subgroupElect()) atomicAdd(flags.lod_slabs, 1u);
        if (gap > 1u && subgroup_in_image && !resumed && subgroupElect()) atomicAdd(flags.spaced_slabs, 1u);
        if (!resumed && (target_level < leaf_depth || gap > 1u)) work_coarse += bitCount(own_live);
        ivec3 clo, chi;
        bool whole_fits = box_fits(clo, chi);
        bool per_ray = !NODE_CACHE || !whole_fits;
        // (Without the influence cache a ray's box reaches more cells at
        // every level than one sample's; one pass could not hold them.)
        bool per_sample = !SLAB_CACHE || (!INFLUENCE_CACHE && !whole_fits);
        uint rays_n = per_ray ? sub_rays : 1u, slices_n = per_sample ? SLICES : 1u;
        uint sub = 0u;
        uint refs_total = 0u;
        do {
            uint sub_ray = per_ray ? sub / slices_n : 0xFFFFFFFFu;
            uint sub_slice = per_sample ? sub % slices_n : 0xFFFFFFFFu;
            float t_a = (float(k + gap * (per_sample ? sub_slice : 0u)) + mid) * step;
            float t_b = per_sample ? t_a : ts[SLICES - 1u];
            sub_box(t_a, t_b, bulge, sub_ray);
            ivec3 blo, bhi;
            bool fits = box_fits(blo, bhi);
            // A ray's samples that do not fit the node cache together go one by
            // one (a single sample always fits).
            uint pieces = (INFLUENCE_CACHE && !fits && !per_sample) ? SLICES : 1u;
            uint piece = 0u;
            do {
                if (pieces > 1u) {
                    float t = (float(k + gap * piece) + mid) * step;
                    sub_box(t, t, bulge, sub_ray);
                    fits = box_fits(blo, bhi);
                }
                live_bits = own_live;
                if (per_ray) live_bits &= lane == sub_ray % size ? ray_samples(sub_ray / size) : 0u;
                if (per_sample) live_bits &= slice_samples(sub_slice);
                if (pieces > 1u) live_bits &= slice_samples(piece);
                uint refs = 0u;
                if (INFLUENCE_CACHE) lane_cost += gather_influence(blo, bhi, refs, cn);
                else lane_cost += gather_home_lists(refs);
                refs_total += refs;
                lane_cost += 1u;
            } while (++piece < pieces);
            ++sub;
        } while (sub < rays_n * slices_n);
        if (mid_paused) { spent += lane_cost; break; }   // its sums are kept below
        float num[LANE_SAMPLES], den[LANE_SAMPLES];
        [[unroll]] for (uint i = 0u; i < LANE_SAMPLES; ++i) { num[i] = acc_num[i]; den[i] = acc_den[i]; }

        if (mode != 0u) {
            // The slab cache in shared memory, for the gradients of iso and mixed shading.
            [[unroll]] for (uint r = 0u; r < RAYS_PER_LANE; ++r) {
                [[unroll]] for (uint s = 0u; s < SLICES; ++s) {
                    slab_num[s * RAYS + ray[r]] = num[r * SLICES + s];
                    slab_den[s * RAYS + ray[r]] = den[r * SLICES + s];
                }
            }
            packet_barrier();
        }

        // Compositing, front to back, slice by slice, each ray of this invocation.
        [[unroll]] for (uint r = 0u; r < RAYS_PER_LANE; ++r) {
            slab_change[r] = 0.0;
            vec4 last_q = vec4(0.0);
            bool first = true;
            // Inside the fluid: this slab gave the ray samples, all covered.
            was_inside[r] = inside[r];
            inside[r] = ((own_live >> (r * SLICES)) & ((1u << SLICES) - 1u)) != 0u;
            [[unroll]] for (uint s = 0u; s < SLICES; ++s) {
                uint i = r * SLICES + s;
                if ((own_live & (1u << i)) == 0u || (mode == 0u && done[r])) continue;
                int ks = int(k + gap * s);
                vec4 before = acc[r];
                inside[r] = inside[r] && den[i] > 0.0;
                float dsum = den[i];
                bool covered = dsum > 0.0;
                float v = covered ? (interpolant == 1u ? num[i] : num[i] / dsum) : 0.0;
                if (mode != 0u) {
                    float iso = cfg.lod.y;
                    if (covered && prev_covered[r] && ((prev_value[r] < iso) != (v < iso)) && !done[r]) {
                        // Section 6: the eye-space gradient from the slab cache, central
                        // differences with the neighbouring rays' samples k (spaced
                        // t * pixel apart) and the backward difference along the ray.
                        uint at = ray[r];
                        float right = local[r].x + 1u < SLAB_EDGE ? slab_value(s, at + 1u, v) : v;
                        float left = local[r].x > 0u ? slab_value(s, at - 1u, v) : v;
                        float below = local[r].y + 1u < SLAB_EDGE ? slab_value(s, at + SLAB_EDGE, v) : v;
                        float above = local[r].y > 0u ? slab_value(s, at - SLAB_EDGE, v) : v;
                        float spacing = max((ORTHO ? 1.0 : float(ks) * step) * cfg.lod.w, 1e-30);
                        vec3 g = vec3((right - left) / (2.0 * spacing), (above - below) / (2.0 * spacing), (v - prev_value[r]) / step);
                        composite_surface(p, iso, view_alignment(g), mode == 1u ? 1.0 : cfg.lod.z, acc[r]);
                    }
                    prev_value[r] = v;
                    prev_covered[r] = covered;
                }
                // (It stands for its steps up to the ray's last, k1: the
                // particles' bounds, a host's depth or a segment's end.)
                float held = float(min(int(gap), k1[r] - ks + 1));
                if (covered && mode != 1u && !done[r]) composite_spaced(p, v, dsum, held, acc[r]);
                // The sample's contribution per step, and how much it changed.
                vec4 q = (acc[r] - before) / held;
                // (A ray just entering counts its jump from nothing.)
                vec4 dq = first ? (was_inside[r] ? vec4(0.0) : abs(q)) : abs(q - last_q);
                slab_change[r] += max(max(dq.r, dq.g), max(dq.b, dq.a));
                last_q = q;
                first = false;
                if (ray_opaque(acc[r]) && writes[r]) done[r] = true;
                if (ks >= k1[r]) done[r] = true;
            }
        }

        // Adaptive sample spacing (DVR), under the error tolerance: a slab
        // m steps apart sums each sample for m steps where the lattice sums
        // m, so over a sample it errs by about (m - 1) / 2 times the change
        // of the contribution per step between samples m apart. The changes
        // between this slab's samples (slab_change, SLICES / (SLICES - 1) of
        // it for the slab's SLICES intervals) estimate the change per step,
        // so what the next slab would err m steps apart; a ray spends the
        // estimated error of every spaced slab from its budget
        // (tolerance.w), and the next slab is spaced where every ray's
        // budget allows it.
        if (adaptive) {
            bool fits2 = true, fits4 = true;
            [[unroll]] for (uint r = 0u; r < RAYS_PER_LANE; ++r) {
                float change = float(SLICES) / float(SLICES - 1u) * slab_change[r];
                float per_step = change / float(gap);
                err_spent[r] = unpackHalf2x16(packHalf2x16(vec2(min(err_spent[r] + 0.5 * float(gap - 1u) * change, 60000.0), 0.0))).x;
                // (Only inside, in this slab and the one before: a ray about
                // to enter the fluid has seen no change yet, and would step
                // over its surface; one just in has seen only the surface's
                // start, which an interpolant without normalisation, SPH's,
                // ramps over a whole support.)
                // (Spacing 2 only where 4 times its estimate fits: with
                // midpoint samples, whose error the estimate does not
                // model, 1 time left 1.45 % of the stability suite's
                // large-supports covered pixels off by more than 3 %, 2
                // times 1.08 %, 4 times 0.66 %: ARCHITECTURE.md.)
                bool counts = writes[r] && !done[r];
                bool in_both = inside[r] && was_inside[r];
                fits2 = fits2 && (!counts || err_spent[r] + spacing_error(2u, in_both, per_step, q_max) <= cfg.tolerance.w);
                fits4 = fits4 && (!counts || err_spent[r] + spacing_error(4u, in_both, per_step, q_max) <= cfg.tolerance.w);
            }
            // (Spacing 8 was tried and not kept: a slab's box is as deep as
            // its samples span, so the particles read per step hardly
            // fall; dam at E = 4 cast 661 ms against E = 1's 690 ms, RMSE
            // 1.5e-2 against 4.1e-3.)
            next_spacing = subgroupAll(fits4) ? 4u : subgroupAll(fits2) ? 2u : 1u;
        }

        // Empty-space skipping: where every node the slab read is empty, each
        // ray may skip to where it leaves the node holding its last sample
        // (the corner node its cell names); a ray that has not entered yet, to
        // its entry. The subgroup (DVR) or the packet takes the smallest.
        uint next = k + gap * SLICES;
        // (Every list the slab read was empty: its own, LOD and ancestors' lists.)
        bool empty_slab = INFLUENCE_CACHE && !per_ray && !per_sample && refs_total == 0u;
        uint limit = 0xFFFFFFFFu;
        if (empty_slab) {
            [[unroll]] for (uint r = 0u; r < RAYS_PER_LANE; ++r) {
                uint live_r = (own_live >> (r * SLICES)) & ((1u << SLICES) - 1u);
                uint limit_r = 0xFFFFFFFFu;
                if (live_r != 0u) {
                    uint s_last = uint(findMSB(live_r));
                    vec3 x = ray_origin + ray_offs[r] + ((float(k + gap * s_last) + mid) * step) * ray_dirs[r];
                    uvec3 side = uvec3(notEqual(node_coords(tree, x, target_level), clo));
                    uint c = side.x << 2u | side.y << 1u | side.z;
                    uint node = c == 0u ? cn[0] : c == 1u ? cn[1] : c == 2u ? cn[2] : c == 3u ? cn[3]
                              : c == 4u ? cn[4] : c == 5u ? cn[5] : c == 6u ? cn[6] : cn[7];
                    limit_r = k + gap * SLICES;
                    if (node != NONE) {
                        OctreeNode n = octree_node(node);
                        float e = level_edge(tree, n.level);
                        vec3 nlo = tree.origin_edge.xyz + vec3(key_coords(n.key)) * e;
                        float te, tx;
                        if (ray_box(ray_origin + ray_offs[r], ray_dirs[r], nlo, nlo + e, te, tx)) limit_r = uint(max(floor(tx / step), 0.0));
                    }
                } else if (!done[r] && k0[r] >= int(k + gap * SLICES)) {
                    limit_r = uint(k0[r]);
                }
                limit = min(limit, limit_r);
            }
        }
        limit = subgroupMin(limit);
        if (mode == 0u) {
            if (empty_slab && limit != 0xFFFFFFFFu) next = max(next, limit);
            if (next > k + gap * SLICES) { [[unroll]] for (uint r = 0u; r < RAYS_PER_LANE; ++r) prev_covered[r] = false; }
            k = next;
            spent += lane_cost;   // every loop of the slab is uniform over the subgroup
            if (lane_cost > 60000u && subgroupElect()) atomicAdd(flags.slab_loop_exceeded, 1u);
        } else {
            // The packet's decisions, from every subgroup's part.
            uint ahead = (iteration + 1u) % 3u;
            bool idle = true;
            [[unroll]] for (uint r = 0u; r < RAYS_PER_LANE; ++r) idle = idle && (!writes[r] || done[r] || int(next) > k1[r]);
            bool subgroup_done = subgroupAll(idle);
            if (subgroupElect()) {
                if (!subgroup_done) atomicAnd(exchange[ahead * X_WORDS + X_STOP], 0u);
                atomicMax(exchange[ahead * X_WORDS + X_COST], lane_cost);
                atomicMin(exchange[ahead * X_WORDS + X_SKIP], empty_slab ? limit : 0u);
            }
            packet_barrier();
            uint m = exchange[ahead * X_WORDS + X_SKIP];
            uint packet_cost = exchange[ahead * X_WORDS + X_COST];
            if (m != 0xFFFFFFFFu && m != 0u) next = max(next, m);
            // (The samples skipped lie in empty nodes.)
            if (next > k + gap * SLICES) { [[unroll]] for (uint r = 0u; r < RAYS_PER_LANE; ++r) prev_covered[r] = false; }
            k = next;
            spent += packet_cost;
            if (packet_cost > 60000u && lid == 0u) atomicAdd(flags.slab_loop_exceeded, 1u);
        }
    }
    // A paused slab keeps its sums and the rounds done in its slot; the next
    // pass goes on from them. Without a slot (the last ones went to other
    // subgroups) it is not marked paused: the next pass computes it again
    // from its start, and no slot being left, without pausing.
    if (mid_paused && my_slot == NONE) {
        uint slot = 0u;
        if (subgroupElect()) slot = atomicAdd(partial[0], 1u);
        slot = subgroupBroadcastFirst(slot);
        if (slot < partial_slots()) my_slot = slot;
        else {
            // Give the count back, so that word 0 ends as the slots taken.
            mid_paused = false;
            if (subgroupElect()) atomicAdd(partial[0], 0xFFFFFFFFu);
        }
    }
    if (mid_paused) {
        uint at = partial_at();
        partial[at] = slab_round;
        [[unroll]] for (uint i = 0u; i < LANE_SAMPLES; ++i) {
            partial[at + 1u + i] = floatBitsToUint(acc_num[i]);
            partial[at + 1u + LANE_SAMPLES + i] = floatBitsToUint(acc_den[i]);
        }
    }
    // The safety net under the cost accounting: a batch lavapipe cut is reported.
    if (loop_limiter_fired(min(pc.budget, 2u) + 1u) && subgroupElect()) atomicAdd(flags.slab_loop_exceeded, 1u);
    [[unroll]] for (uint r = 0u; r < RAYS_PER_LANE; ++r) {
        if (writes[r]) image[pixel[r].y * p.image.x + pixel[r].x] = acc[r];
        uint kept = (finished ? 0u : 1u) | (prev_covered[r] ? 2u : 0u) | (mid_paused ? 4u : 0u)
                  | uint(findLSB(next_spacing)) << 3u | (inside[r] ? 32u : 0u) | packHalf2x16(vec2(min(err_spent[r], 60000.0), 0.0)) << 16u;
        tc_rays[packet * RAYS + ray[r]] = uvec4(k, interest, kept,
                                                mode == 0u ? my_slot + 1u : floatBitsToUint(prev_value[r]));
    }
    // An unfinished packet goes on the next pass's list once. DVR's subgroups
    // never wait for each other: the first of them to stop unfinished in this
    // pass marks the packet (its mark word: the last pass + 1 that listed it)
    // and lists it; iso and mixed modes gather the packet's answer in shared
    // memory behind the barrier below.
    if (mode == 0u) {
        if (!finished && subgroupElect()) {
            uint mark = atomicMax(active_packets[2u * packet_count + packet], pc.pass + 1u);
            if (mark < pc.pass + 1u) active_packets[(pc.pass & 1u) * packet_count + atomicAdd(unfinished[pc.pass].x, 1u)] = packet;
        }
    } else if (!finished && subgroupElect()) atomicOr(packet_unfinished, 1u);
    work_add_subgroup(WORK_CANDIDATE_TESTS, work_tests);
    work_add_subgroup(WORK_USEFUL_PAIRS, work_useful);
    work_add_subgroup(WORK_KERNEL_EVALUATIONS, work_kernels);
    work_add_subgroup(WORK_REFERENCES_READ, work_refs);
    work_add_subgroup(WORK_SAMPLES, work_samples);
    work_add_subgroup(WORK_COARSE_SAMPLES, work_coarse);
    if (subgroupElect()) work_add(WORK_NODE_CACHE_FILLS, work_fills);
    if (mode != 0u) {
        packet_barrier();
        if (lid == 0u) {
            work_add(WORK_BARRIERS, work_barriers);
            if (packet_unfinished != 0u) active_packets[(pc.pass & 1u) * packet_count + atomicAdd(unfinished[pc.pass].x, 1u)] = packet;
        }
    }
}
