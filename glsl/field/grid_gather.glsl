// Eq. (1) at one point, gathering neighbours through the basic uniform grid.
// The including shader declares the buffers named below.
// CPU twin: src/field.rs (the same sums in f64) and src/grid.rs.
#include "shared/kernels.glsl"
#include "grid/cell.glsl"

// Loop iterations one invocation may spend (lavapipe's limit is 65535 for all loops together).
const uint GATHER_BUDGET = 60000u;

// (numerator, denominator) of eq. (1); x: sum of q_i w_i (Shepard) or of
// V_i q_i w_i (SPH), y: sum of w_i. Visits each slot once even when cells
// share a hashed slot, so no particle counts twice (dense slots are distinct).
vec2 grid_gather(vec3 x, GridParams g, uint kernel, uint interpolant, uint count, inout uint iterations) {
    ivec3 c = grid_cell_unclamped(x, g);
    uint visited[27];
    uint n_visited = 0u;
    float num = 0.0;
    float den = 0.0;
    for (int dz = -1; dz <= 1; ++dz)
    for (int dy = -1; dy <= 1; ++dy)
    for (int dx = -1; dx <= 1; ++dx) {
        ivec3 nc = c + ivec3(dx, dy, dz);
        if (!grid_cell_valid(nc, g)) continue;
        uint slot = grid_slot(nc, g);
        if (g.flags.x == 0u) {   // hashed: distinct cells may share a slot
            // These iterations count toward lavapipe's limit too.
            iterations += n_visited;
            bool seen = false;
            for (uint s = 0u; s < n_visited; ++s) seen = seen || visited[s] == slot;
            if (seen) continue;
            visited[n_visited++] = slot;
        }
        uint begin = cell_start[slot];
        uint end = min(cell_end[slot], count);   // bounded even for a corrupt table
        // lavapipe stops a shader whose loops together pass 65535 iterations:
        // stay below that, and let the caller report the shortfall.
        iterations += 1u;
        uint budget_end = iterations < GATHER_BUDGET ? min(end, begin + (GATHER_BUDGET - iterations)) : begin;
        iterations += end - begin;
        for (uint j = begin; j < budget_end; ++j) {
            vec4 p = sorted_pos_h[j];
            vec3 d = x - p.xyz;
            float d2 = dot(d, d);
            if (d2 < p.w * p.w) {
                float w = kernel_weight(kernel, d2, p.w);
                float q = sorted_value[j];
                num += (interpolant == 1u ? sorted_volume[j] * q : q) * w;
                den += w;
            }
        }
    }
    return vec2(num, den);
}
