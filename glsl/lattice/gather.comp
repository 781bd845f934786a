#version 460
// Sampling a lattice through bricks (lattice/common.glsl): per point, the
// sums over its brick's list of particles (sorted pairs; lattice/pairs.comp).
//  - columns (`project`): sum_i w_i q_i Y_i(r_perp) and sum_i w_i Y_i, with
//    Y the kernel integrated along a2, from a table in u = r_perp^2 / h^2
//    (src/data/field.rs, ColumnKernel: norm * F(u));
//  - points (`slice`, `grid`): eq. (1)'s numerator (q_i W_i, or V_i q_i W_i
//    for the SPH interpolant, V_i = w_i) and sum_i W_i.
// A workgroup is a block of points (32x64x1 on a one-layer lattice, 32
// per invocation, else 8x8x16, 16; lattice_block; only blocks whose brick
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
// 1 where every particle's position and factors are finite: a point that
// a support misses then adds 0 * shape(1) = exactly 0 with no select.
// (The interpolant is in the factors.)
layout(constant_id = 2) const uint FINITE_FACTORS = 0u;
// 1 on a lattice of several layers (a grid), 0 on one (lattice_layer).
layout(constant_id = 3) const uint LAYERED = 0u;

layout(std430, set = 0, binding = 0) readonly buffer BrickStart { uint brick_start[]; };
layout(std430, set = 0, binding = 1) readonly buffer BrickEnd { uint brick_end[]; };
layout(set = 0, binding = 2) uniform usamplerBuffer order;   // per pair in brick order: its particle
layout(set = 0, binding = 3) uniform samplerBuffer pos_h;    // per particle: a0, a1, a2, h
// Per particle, made on the host (one texel, so a round fetches two per
// pair): what a unit of shape adds to the numerator and to the
// denominator, and 1 / h. Points: (V q or q) norm / h^3, norm / h^3;
// columns: w q / h^2, w / h^2 (the table holds the norm).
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

// Y(r_perp, h) h^2 from u = r_perp^2 / h^2 <= 1: the table at u, linearly
// interpolated (0 at u = 1: the last step's start plus its whole rise). One
// texel per test holds both ends of the step.
float column_shape(float u) {
    float x = u * float(pc.bricks.z);
    float i = min(floor(x), float(pc.bricks.z - 1u));
    vec2 step_at = texelFetch(column_table, int(i)).xy;
    return step_at.x + step_at.y * (x - i);
}

// Whether the invocation's point m (its first at `first_at`) lies in the
// lattice, and its index there.
bool lattice_point(uvec3 first_at, uint m, out uint point) {
    uvec3 at = first_at + lattice_layer(m);
    point = (at.z * pc.dims.y + at.y) * pc.dims.x + at.x;
    return all(lessThan(at, pc.dims.xyz));
}

void main() {
    uvec3 block = lattice_block();
    uvec3 grid = (pc.dims.xyz + block - 1u) / block;
    uint listed = gl_WorkGroupID.y * LIST_ROW + gl_WorkGroupID.x;
    if (listed >= dispatch_args.w) return;   // the last row's tail
    uint id = blocks[listed];
    uvec3 block_at = uvec3(id % grid.x, (id / grid.x) % grid.y, id / (grid.x * grid.y));
    uint l = gl_LocalInvocationID.x;
    uvec3 first_at = block_at * block + lattice_invocation_at(l);
    // The brick of the block's nearest point in the lattice: the same for
    // every point of the block (bricks are multiples of blocks).
    uvec3 b = min(block_at * block, pc.dims.xyz - 1u) / pc.brick.xyz;
    uint brick = (b.z * pc.bricks.x + b.y) * pc.brick.w + b.x;
    uint start = brick_start[brick];
    uint end = max(min(brick_end[brick], pc.bricks.w), start);   // bounded even for a corrupt table
    // Per point of this invocation: where it is, whether it lies in the
    // lattice, its sums so far. Every point of a block walks the same
    // rounds, so an unfinished one resumes where the block does.
    const uint P = LAYERED == 1u ? 16u : 32u;   // as lattice_layer
    // (Only the sums stay live through the rounds: where a point is and
    // whether it lies in the lattice are found again at the end.)
    vec2 s[P];
    uint resume = DONE;
    for (uint m = 0u; m < P; ++m) {
        uint point;
        bool inside = lattice_point(first_at, m, point);
        s[m] = vec2(0.0);
        uint next = start;
        if (pc.mode.w > 0u && inside) {
            next = next_pair[point];
            s[m] = samples[point];
        }
        if (inside) resume = min(resume, next);
    }
    // The invocation's first point (its others lie at higher indices on
    // each axis, lattice_layer).
    vec3 c0 = pc.first.xyz + vec3(first_at) * pc.spacing.xyz;
    // Points outside the lattice still take part in the subgroup's rounds
    // (their reads serve the others) but keep nothing.
    bool keeps = resume != DONE;
    uint j = subgroupMin(resume);
    if (j == DONE) return;
    j = clamp(j, start, end);
    const bool column = MODE == LATTICE_COLUMN;
    // (A subgroup wider than the workgroup has only its first 64 lanes.)
    uint size = min(gl_SubgroupSize, 64u);
    // The box of the subgroup's points: a round tests at them only the
    // pairs whose support reaches it (on a Sedov 128^3 grid a brick's list
    // held 5 times the particles reaching a point). Per axis the box's face
    // is one of the points' own coordinates, so its distance to a particle
    // is at most that of every point; the margin covers the rounding of the
    // tests below. A pair left out would have added exactly 0.
    vec3 box_lo = c0;
    vec3 box_hi = pc.first.xyz + vec3(first_at + lattice_layer(P - 1u)) * pc.spacing.xyz;
    box_lo = subgroupMin(box_lo);
    box_hi = subgroupMax(box_hi);
    // An invocation's points (lattice_layer): at point m = i + XN t, in
    // units of a pair's h, u = x_i + yz_t, the squared offsets along a0
    // and across it; each pair's P u take XN + P / XN squares and P adds.
    const uint XN = LAYERED == 1u ? 2u : 4u;
    const uint TN = P / XN;
    uint rounds = min((end - j + size - 1u) / size, max(pc.budget / (size + 2u), 1u));
    for (uint n = 0u; n < rounds; ++n, j += size) {
        // (a0, a1, a2, 1 / h) and the two factors: once per pair, not per
        // test; past the list's end all 0, which adds nothing.
        uint mine = j + gl_SubgroupInvocationID;
        vec4 p = vec4(0.0);
        vec2 f = vec2(0.0);
        if (mine < end) {
            uint i = texelFetch(order, int(mine)).x;
            p = texelFetch(pos_h, int(i));
            vec4 fi = texelFetch(factors, int(i));
            p.w = fi.z;
            f = fi.xy;
        }
        vec3 off = max(max(box_lo - p.xyz, p.xyz - box_hi), vec3(0.0));
        if (column) off.z = 0.0;
        bool near = mine < end && dot(off, off) * (p.w * p.w) < 1.0 + 1.0e-3;
        uvec4 near_lanes = subgroupBallot(near);
        // The lanes holding a near pair, in lane order (the sums' order is
        // the list's): 32 at a time.
        for (uint word = 0u; word < (size + 31u) / 32u; ++word)
        for (uint bits = near_lanes[word]; bits != 0u; bits &= bits - 1u) {
            uint k = word * 32u + uint(findLSB(bits));
            vec4 pk = subgroupShuffle(p, k);
            vec2 fk = subgroupShuffle(f, k);
            // The first point's offset and the lattice's steps in units
            // of h.
            vec3 d = (c0 - pk.xyz) * pk.w;
            if (column) d.z = 0.0;
            vec3 st = pc.spacing.xyz * pk.w;
            float x[XN], yz[TN];
            for (uint i = 0u; i < XN; ++i) {
                float xi = d.x + float(i) * st.x;
                x[i] = xi * xi;
            }
            for (uint t = 0u; t < TN; ++t) {
                float y = d.y + float(LAYERED == 1u ? t & 1u : t) * st.y;
                float z = d.z + float(LAYERED == 1u ? t >> 1u : 0u) * st.z;
                yz[t] = y * y + z * z;
            }
            for (uint m = 0u; m < P; ++m) {
                // A point the support misses adds exactly 0, even for a
                // value or weight that is not finite, as in the twin: u is
                // clamped to 1, where every shape is exactly 0, and only
                // factors that are not finite need a select on u < 1 (not
                // a branch: one that some lane of a SIMD batch takes saves
                // nothing; 10-25 % faster on lavapipe).
                float u = min(x[m % XN] + yz[m / XN], 1.0);
                float shape = column ? column_shape(u) : kernel_shape_u(KERNEL, u);
                vec2 add = fk * shape;
                s[m] += FINITE_FACTORS == 1u || u < 1.0 ? add : vec2(0.0);
            }
        }
    }
    j = min(j, end);
    if (!keeps) return;
    bool finished = j >= end;
    for (uint m = 0u; m < P; ++m) {
        uint point;
        if (!lattice_point(first_at, m, point)) continue;
        samples[point] = s[m];
        next_pair[point] = finished ? DONE : j;
        if (!finished) atomicAdd(unfinished[pc.mode.w], 1u);
    }
}
