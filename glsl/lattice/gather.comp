#version 460
// Sampling a lattice through bricks (lattice/common.glsl): per point, the
// sums over its brick's list of particles (sorted pairs; lattice/pairs.comp).
//  - columns (`project`): sum_i w_i q_i Y_i(r_perp) and sum_i w_i Y_i, with
//    Y the kernel integrated along a2, from a table in u = r_perp^2 / h^2
//    (src/data/field.rs, ColumnKernel: norm * F(u));
//  - points (`slice`, `grid`): eq. (1)'s numerator (q_i W_i, or V_i q_i W_i
//    for the SPH interpolant, V_i = w_i) and sum_i W_i.
// A workgroup is a block of 512 points (8x64x1 on a one-layer lattice,
// else 8x8x8; 8 per invocation, lattice_block; only blocks whose brick
// holds pairs, lattice/blocks.comp) inside one brick, so its subgroups
// walk one list together: each
// round an invocation reads one pair's particle (its position and its
// factors, two texels) and every invocation takes by shuffle each that
// reaches the subgroup's points. Writes
// (numerator, denominator). Resumable: a pass spends at most `budget`
// iterations per SIMD batch and the next pass goes on.
// CPU twins: src/render/projection.rs (project_reference) and the f64
// reference field (src/render/reference.rs).
#extension GL_KHR_shader_subgroup_shuffle : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_vote : require
#extension GL_KHR_shader_subgroup_ballot : require
#include "lattice/common.glsl"
#include "shared/kernels.glsl"

layout(local_size_x = 64) in;   // 1-D: lavapipe numbers subgroups reliably only in 1-D workgroups

// What the gather sums, as specialization constants: each variant holds
// only its own per-test code (lavapipe runs both sides of a branch).
layout(constant_id = 0) const uint MODE = 0u;          // LATTICE_COLUMN or LATTICE_POINTS
layout(constant_id = 1) const uint KERNEL = 0u;        // KERNEL_* of shared/kernels.glsl
layout(constant_id = 2) const uint INTERPOLANT = 0u;   // 0 Shepard, 1 SPH

layout(std430, set = 0, binding = 0) readonly buffer BrickStart { uint brick_start[]; };
layout(std430, set = 0, binding = 1) readonly buffer BrickEnd { uint brick_end[]; };
layout(set = 0, binding = 2) uniform usamplerBuffer order;   // per pair in brick order: its particle
layout(set = 0, binding = 3) uniform samplerBuffer pos_h;    // per particle: a0, a1, a2, h
// Per particle: q, w, 1 / h^2, 1 / h^3 (one texel: on lavapipe a round's
// fetches cost more than its tests).
layout(set = 0, binding = 4) uniform samplerBuffer factors;
layout(set = 0, binding = 5) uniform samplerBuffer column_table;   // per step: norm * F(u) at its start, and its rise
layout(std430, set = 0, binding = 6) buffer Samples { vec2 samples[]; };   // also the sums between passes
// Per point: the next pair of its brick's list; 0xFFFFFFFF once finished.
layout(std430, set = 0, binding = 7) buffer GatherState { uint next_pair[]; };
// Per pass: points it left unfinished.
layout(std430, set = 0, binding = 8) buffer Unfinished { uint unfinished[]; };
// The blocks to sample (lattice/blocks.comp): one workgroup each, in rows
// of LIST_ROW workgroups; their count in the dispatch buffer's w.
layout(std430, set = 0, binding = 9) readonly buffer Blocks { uint blocks[]; };
layout(std430, set = 0, binding = 10) readonly buffer Dispatch { uvec4 dispatch_args; };
const uint LIST_ROW = 32768u;   // as lattice/dispatch.comp

const uint DONE = 0xFFFFFFFFu;

// Y(r_perp, h) from u = r_perp^2 / h^2 <= 1 and 1 / h^2: the table at u,
// linearly interpolated, times 1 / h^2 (0 at u = 1: the last step's start
// plus its whole rise). One texel per test holds both ends of the step.
float column_weight(float u, float inv_h2) {
    float x = u * float(pc.bricks.z);
    float i = min(floor(x), float(pc.bricks.z - 1u));
    vec2 step_at = texelFetch(column_table, int(i)).xy;
    return (step_at.x + step_at.y * (x - i)) * inv_h2;
}

void main() {
    uvec3 block = lattice_block();
    uvec3 grid = (pc.dims.xyz + block - 1u) / block;
    uint listed = gl_WorkGroupID.y * LIST_ROW + gl_WorkGroupID.x;
    if (listed >= dispatch_args.w) return;   // the last row's tail
    uint id = blocks[listed];
    uvec3 block_at = uvec3(id % grid.x, (id / grid.x) % grid.y, id / (grid.x * grid.y));
    uint l = gl_LocalInvocationID.x;
    // The invocation's place in the 8x8 tile: 8 consecutive invocations
    // in 4x2, 16 in 8x2, 32 in 8x4, so that a subgroup's points lie close
    // together (the box a round's pairs are culled by).
    uvec2 tile = uvec2((l & 3u) | ((l >> 1u) & 4u), ((l >> 2u) & 1u) | ((l >> 3u) & 6u));
    uvec3 first_at = block_at * block + uvec3(tile.x, pc.dims.z == 1u ? tile.y * LATTICE_POINTS_PER_INVOCATION : tile.y, 0u);
    // The brick of the block's nearest point in the lattice: the same for
    // every point of the block (bricks are multiples of blocks).
    uvec3 b = min(block_at * block, pc.dims.xyz - 1u) / pc.brick.xyz;
    uint brick = (b.z * pc.bricks.x + b.y) * pc.brick.w + b.x;
    uint start = brick_start[brick];
    uint end = max(min(brick_end[brick], pc.bricks.w), start);   // bounded even for a corrupt table
    // Per point of this invocation: where it is, whether it lies in the
    // lattice, its sums so far. Every point of a block walks the same
    // rounds, so an unfinished one resumes where the block does.
    const uint P = LATTICE_POINTS_PER_INVOCATION;
    vec3 c[P];
    vec2 s[P];
    bool inside[P];
    uint point[P];
    uint resume = DONE;
    for (uint m = 0u; m < P; ++m) {
        uvec3 at = first_at + lattice_layer(m);
        inside[m] = all(lessThan(at, pc.dims.xyz));
        point[m] = (at.z * pc.dims.y + at.y) * pc.dims.x + at.x;
        c[m] = pc.first.xyz + vec3(at) * pc.spacing.xyz;
        s[m] = vec2(0.0);
        uint next = start;
        if (pc.mode.w > 0u && inside[m]) {
            next = next_pair[point[m]];
            s[m] = samples[point[m]];
        }
        if (inside[m]) resume = min(resume, next);
    }
    // Points outside the lattice still take part in the subgroup's rounds
    // (their reads serve the others) but keep nothing.
    bool keeps = resume != DONE;
    uint j = subgroupMin(resume);
    if (j == DONE) return;
    j = clamp(j, start, end);
    const bool column = MODE == LATTICE_COLUMN;
    const bool sph = INTERPOLANT == 1u;
    // (A subgroup wider than the workgroup has only its first 64 lanes.)
    uint size = min(gl_SubgroupSize, 64u);
    // The box of the subgroup's points: a round tests at them only the
    // pairs whose support reaches it (on a Sedov 128^3 grid a brick's list
    // held 5 times the particles reaching a point). Per axis the box's face
    // is one of the points' own coordinates, so its distance to a particle
    // is at most that of every point, rounding alike; the margin covers the
    // sums' rounding. A pair left out would have added exactly 0.
    vec3 box_lo = c[0], box_hi = c[0];
    for (uint m = 1u; m < P; ++m) {
        box_lo = min(box_lo, c[m]);
        box_hi = max(box_hi, c[m]);
    }
    box_lo = subgroupMin(box_lo);
    box_hi = subgroupMax(box_hi);
    uint rounds = min((end - j + size - 1u) / size, max(pc.budget / (size + 2u), 1u));
    for (uint n = 0u; n < rounds; ++n, j += size) {
        // (a0, a1, a2, 1 / h^2) and (q, w, 1 / h^3): once per pair, not per
        // test; past the list's end all 0, which adds nothing.
        uint mine = j + gl_SubgroupInvocationID;
        vec4 p = vec4(0.0);
        vec3 aux = vec3(0.0);
        if (mine < end) {
            uint i = texelFetch(order, int(mine)).x;
            p = texelFetch(pos_h, int(i));
            vec4 f = texelFetch(factors, int(i));
            p.w = f.z;
            aux = f.xyw;
        }
        vec3 off = max(max(box_lo - p.xyz, p.xyz - box_hi), vec3(0.0));
        if (column) off.z = 0.0;
        bool near = mine < end && dot(off, off) * p.w < 1.0 + 1.0e-3;
        uvec4 near_lanes = subgroupBallot(near);
        // The lanes holding a near pair, in lane order (the sums' order is
        // the list's): 32 at a time.
        for (uint word = 0u; word < (size + 31u) / 32u; ++word)
        for (uint bits = near_lanes[word]; bits != 0u; bits &= bits - 1u) {
            uint k = word * 32u + uint(findLSB(bits));
            vec4 pk = subgroupShuffle(p, k);
            vec3 ak = subgroupShuffle(aux, k);
            for (uint m = 0u; m < P; ++m) {
                vec3 r = c[m] - pk.xyz;
                if (column) r.z = 0.0;
                // A select on u < 1, not a branch (one that some lane of a
                // SIMD batch takes saves nothing; 10-25 % faster on
                // lavapipe): a point the support misses adds exactly 0,
                // even for a value or weight that is not finite, as in the
                // twin. (u is clamped for the kernel and the table.)
                float u = min(dot(r, r) * pk.w, 1.0);
                if (column) {
                    float wy = ak.y * column_weight(u, pk.w);
                    s[m] += u < 1.0 ? vec2(wy * ak.x, wy) : vec2(0.0);
                } else {
                    float w = kernel_weight_q(KERNEL, sqrt(u), ak.z);
                    s[m] += u < 1.0 ? vec2((sph ? ak.y * ak.x : ak.x) * w, w) : vec2(0.0);
                }
            }
        }
    }
    j = min(j, end);
    if (!keeps) return;
    bool finished = j >= end;
    for (uint m = 0u; m < P; ++m) {
        if (!inside[m]) continue;
        samples[point[m]] = s[m];
        next_pair[point[m]] = finished ? DONE : j;
        if (!finished) atomicAdd(unfinished[pc.mode.w], 1u);
    }
}
