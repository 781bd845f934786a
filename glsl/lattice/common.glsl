// Sampling a regular lattice of points through bricks of it (`project`,
// `slice`, `grid` on the GPU): the push constants, and each particle's box
// of bricks. Coordinates are in the lattice's axes (a0, a1, a2): the host
// uploads each particle as (its coordinates on a0, a1, a2, its support h).
// Point (i0, i1, i2) lies at first + i * spacing, output index
// (i2 * n1 + i1) * n0 + i0. A column lattice (`project`) has one point
// along a2 and integrates the particles along it: their a2 is ignored.
// CPU twin: src/render/lattice.rs (brick_box, Bricks).
#ifndef TOPOCAST_LATTICE_COMMON_GLSL
#define TOPOCAST_LATTICE_COMMON_GLSL

const uint LATTICE_COLUMN = 0u;   // sum_i w_i q_i Y_i(r_perp) and sum_i w_i Y_i
const uint LATTICE_POINTS = 1u;   // eq. (1)'s sums at each point

layout(push_constant) uniform Push {
    vec4 first;     // xyz: point (0, 0, 0)
    vec4 spacing;   // xyz: the step along a0, a1, a2
    uvec4 dims;     // xyz: points along a0, a1, a2; w: particles
    uvec4 brick;    // xyz: a brick's edge in points (multiples of the workgroup's block); w: bricks along a0
    uvec4 bricks;   // x: bricks along a1, y: along a2, z: the column table's steps, w: pairs
    uvec4 mode;     // x: LATTICE_COLUMN or LATTICE_POINTS, y: kernel, z: interpolant (0 Shepard, 1 SPH), w: pass (x-z: also the gather's specialization)
    uint budget;    // loop iterations a pass may spend per SIMD batch
} pc;

// The workgroup's block: 32x64x1 on a one-layer lattice, else 8x8x16.
// (Lattice::block.)
uvec3 lattice_block() {
    return pc.dims.z == 1u ? uvec3(32u, 64u, 1u) : uvec3(8u, 8u, 16u);
}

// An invocation's points: 4x8 on a one-layer lattice, else 2x2x4 (boxes
// near a square or cube, so that the box a subgroup culls its pairs by is
// too). Point m lies at (m & 3, m >> 2) along (a0, a1) on one layer, else
// at (m & 1, (m >> 1) & 1, m >> 2). (On a grid, 32 points per invocation
// took no less time than 16 on lavapipe; on a slice 0.9 of it.)
uvec3 lattice_layer(uint m) {
    return pc.dims.z == 1u ? uvec3(m & 3u, m >> 2u, 0u) : uvec3(m & 1u, (m >> 1u) & 1u, m >> 2u);
}

// The invocation's first point in its block. A subgroup's points lie
// close together: 8 consecutive invocations make 4x2 of them (16x16
// points) on one layer, else 2x2x2 (4x4x8 points), and 16, 32, 64 grow
// the box along every axis in turn.
uvec3 lattice_invocation_at(uint l) {
    if (pc.dims.z == 1u)   // 8 across a0, 8 along a1
        return uvec3(4u * ((l & 3u) | ((l >> 1u) & 4u)), 8u * (((l >> 2u) & 1u) | ((l >> 3u) & 6u)), 0u);
    uvec3 i = uvec3((l & 1u) | ((l >> 2u) & 2u), ((l >> 1u) & 1u) | ((l >> 3u) & 2u), ((l >> 2u) & 1u) | ((l >> 4u) & 2u));
    return uvec3(2u, 2u, 4u) * i;
}

// The bricks whose points may lie within a support of h at p: the points'
// range widened by one on each side against rounding; x > (empty) where
// the support misses the lattice or h <= 0. Returns lo in .xyz of the
// first, hi in the second.
bool brick_box(vec3 p, float h, out uvec3 lo, out uvec3 hi) {
    // On a one-layer lattice of points (a slice) the support meets the
    // plane in a disc: its radius bounds the box (grown a little for the
    // float rounding of the gather's own test).
    float r = h;
    if (pc.mode.x == LATTICE_POINTS && pc.dims.z == 1u) {
        float dz = p.z - pc.first.z;
        r = sqrt(max(h * h - dz * dz, 0.0)) * (1.0 + 1.0e-5) + 1.0e-6 * h;
    }
    vec3 ext = vec3(r, r, h);
    vec3 a = ceil((p - ext - pc.first.xyz) / pc.spacing.xyz) - 1.0;
    vec3 b = floor((p + ext - pc.first.xyz) / pc.spacing.xyz) + 1.0;
    vec3 top = vec3(pc.dims.xyz) - 1.0;
    lo = uvec3(0u);
    hi = uvec3(0u);
    if (pc.mode.x == LATTICE_COLUMN) {   // a column meets every particle along a2
        a.z = 0.0;
        b.z = 0.0;
    } else if (pc.dims.z == 1u) {
        // One layer (a slice): the plane itself, which a support meets only
        // within h of it (a2's spacing means nothing; widening by a point
        // would take in every particle within h + 1 of it).
        if (!(abs(p.z - pc.first.z) <= h * (1.0 + 1.0e-6))) return false;
        a.z = 0.0;
        b.z = 0.0;
    }
    if (!(h > 0.0) || any(greaterThan(a, top)) || any(lessThan(b, vec3(0.0)))) return false;
    lo = uvec3(clamp(a, vec3(0.0), top)) / pc.brick.xyz;
    hi = uvec3(clamp(b, vec3(0.0), top)) / pc.brick.xyz;
    return true;
}

#endif
