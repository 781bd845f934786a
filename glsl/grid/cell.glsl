// Cell and hash-slot of a position in the basic raycaster's uniform grid.
// Shared by grid/cell_keys.comp (build) and field/grid_gather.glsl (gather) so
// that both compute the same cell. CPU twin: src/render/grid.rs (grid_cell, grid_slot).
#include "shared/types.glsl"

ivec3 grid_cell_unclamped(vec3 p, GridParams g) {
    return ivec3(floor((p - g.origin_cell.xyz) / g.origin_cell.w));
}

bool grid_cell_valid(ivec3 c, GridParams g) {
    return all(greaterThanEqual(c, ivec3(0))) && all(lessThan(c, ivec3(g.dims_mask.xyz)));
}

// Integer mixing (lowbias32) so that a hashed table spreads neighbouring cells.
uint grid_hash(uint x) {
    x ^= x >> 16;
    x *= 0x7feb352du;
    x ^= x >> 15;
    x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}

uint grid_slot(ivec3 c, GridParams g) {
    uint linear = uint(c.x) + g.dims_mask.x * (uint(c.y) + g.dims_mask.y * uint(c.z));
    return g.flags.x != 0u ? linear : (grid_hash(linear) & g.dims_mask.w);
}
