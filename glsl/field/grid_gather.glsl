// Eq. (1) at one point, gathering neighbours through the basic uniform grid.
// The including shader declares the buffers named below.
// CPU twin: src/data/field.rs (the same sums in f64) and src/render/grid.rs.
//
// Resumable: lavapipe ends a shader's loops once their iterations together
// reach 65535 per SIMD batch, and one point in a dense cell can need more.
// The gather spends at most `budget` iterations, counted as the batch spends
// them (a loop runs while any lane needs it, so every lane adds the
// subgroup's longest trip), and says where it stopped.
#extension GL_KHR_shader_subgroup_arithmetic : require
#include "shared/kernels.glsl"
#include "grid/cell.glsl"

const uint NO_PARTICLE = 0xFFFFFFFFu;

// The cell grid/cell_keys.comp gave a particle: in a hashed grid distinct
// cells may share a slot, and a particle counts only when its own cell is
// visited, so none counts twice (and no list of visited slots is kept).
ivec3 grid_home_cell(vec3 p, GridParams g) {
    return clamp(grid_cell_unclamped(p, g), ivec3(0), ivec3(g.dims_mask.xyz) - 1);
}

// Work done by this invocation's gathers (read by raycast/basic.comp into
// its work counters, shared/work.glsl): particles visited in the 27 cells,
// distance tests, and tests inside the support (each then evaluates the kernel).
uint gather_visited = 0u, gather_tests = 0u, gather_useful = 0u;

// Adds particle j's term at x to (num, den): num sums q_i w_i (Shepard) or
// V_i q_i w_i (SPH), den sums w_i.
void grid_add(vec3 x, uint j, uint kernel, uint interpolant, inout float num, inout float den) {
    vec4 p = texelFetch(sorted_pos_h, int(j));
    vec3 d = x - p.xyz;
    float d2 = dot(d, d);
    ++gather_tests;
    if (d2 < p.w * p.w) {
        ++gather_useful;
        float w = kernel_weight(kernel, d2, p.w);
        float q = texelFetch(sorted_value, int(j)).x;
        num += (interpolant == 1u ? texelFetch(sorted_volume, int(j)).x * q : q) * w;
        den += w;
    }
}

// Gathers x's 27 cells from (cell, next) on into (num, den). Returns true
// when the last cell is done; false when `spent` reached `budget` first, with
// (cell, next) where to go on. Start a point with cell = 0, next = NO_PARTICLE.
bool grid_gather_resume(vec3 x, GridParams g, uint kernel, uint interpolant, uint count, uint budget,
                        inout uint cell, inout uint next, inout float num, inout float den, inout uint spent) {
    ivec3 c = grid_cell_unclamped(x, g);
    bool hashed = g.flags.x == 0u;
    for (; cell < 27u; ++cell) {
        ivec3 nc = c + ivec3(int(cell % 3u) - 1, int((cell / 3u) % 3u) - 1, int(cell / 9u) - 1);
        uint begin = 0u;
        uint end = 0u;
        if (grid_cell_valid(nc, g)) {
            uint slot = grid_slot(nc, g);
            begin = cell_start[slot];
            end = max(min(cell_end[slot], count), begin);   // bounded even for a corrupt table
        }
        if (next != NO_PARTICLE) begin = clamp(next, begin, end);
        uint trip = min(end - begin, budget - min(spent, budget));
        // The cell loop's iteration, and the particle loop's trips plus its
        // exit (gallivm's limiter counts the iteration that leaves a loop too).
        spent = subgroupMax(spent) + subgroupMax(trip) + 2u;
        gather_visited += trip;
        for (uint j = begin; j < begin + trip; ++j) {
            if (hashed && any(notEqual(grid_home_cell(texelFetch(sorted_pos_h, int(j)).xyz, g), nc))) continue;
            grid_add(x, j, kernel, interpolant, num, den);
        }
        next = NO_PARTICLE;
        if (begin + trip < end) {   // the budget ran out inside this cell
            next = begin + trip;
            return false;
        }
        if (spent >= budget && cell + 1u < 27u) {
            cell += 1u;
            return false;
        }
    }
    spent += 1u;   // the cell loop's exit
    return true;
}
