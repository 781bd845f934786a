#version 460
// `topocast project`: per pixel centre, the column integral
// sum_i w_i q_i Y_i(r_perp) and its weight sum_i w_i Y_i over the particles
// of the pixel's tile (the pairs sorted by tile; field/project_pairs.comp).
// An 8x8 workgroup lies in one tile (tiles are multiples of 8 pixels), so
// its invocations walk the same list: every fetch is the same texel for the
// whole subgroup. Y is the kernel integrated along the line of sight, from a
// table in u = r_perp^2 / h^2 (src/data/field.rs, ColumnKernel: norm * F(u)).
// Writes (numerator, denominator). Resumable: a pass spends at most `budget`
// iterations and the next pass goes on from where it stopped.
// CPU twin: src/render/projection.rs (project_reference, in f64).
#extension GL_KHR_shader_subgroup_shuffle : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_vote : require
#include "field/project_common.glsl"

// A 1-D workgroup of 64 (lavapipe numbers subgroups reliably only in 1-D
// workgroups): invocation i is pixel (i % 8, i / 8) of an 8x8 block, whose
// subgroups all lie in one tile.
layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer TileStart { uint tile_start[]; };
layout(std430, set = 0, binding = 1) readonly buffer TileEnd { uint tile_end[]; };
// Per pair in tile order, a copy of its particle: (u, v, w, h) and q.
layout(set = 0, binding = 2) uniform samplerBuffer sorted_pos_h;
layout(set = 0, binding = 3) uniform samplerBuffer sorted_q;
layout(set = 0, binding = 4) uniform samplerBuffer column_table;   // norm * F(u), intervals + 1 texels
layout(std430, set = 0, binding = 5) buffer Samples { vec2 samples[]; };   // also the sums between passes
// Per pixel: the next pair of its tile's list; 0xFFFFFFFF once finished.
layout(std430, set = 0, binding = 6) buffer GatherState { uint next_pair[]; };
// Per pass: pixels it left unfinished.
layout(std430, set = 0, binding = 7) buffer Unfinished { uint unfinished[]; };

const uint DONE = 0xFFFFFFFFu;

// Y(r_perp, h) from u = r_perp^2 / h^2 < 1 and 1 / h^2: the table at u,
// linearly interpolated, times 1 / h^2.
float column_weight(float u, float inv_h2) {
    float x = u * float(pc.intervals);
    float i = min(floor(x), float(pc.intervals - 1u));
    float a = texelFetch(column_table, int(i)).x;
    float b = texelFetch(column_table, int(i) + 1).x;
    return mix(a, b, x - i) * inv_h2;
}

void main() {
    uvec2 block = gl_WorkGroupID.xy;   // one workgroup per 8x8 block of pixels
    uvec2 px = block * 8u + uvec2(gl_LocalInvocationID.x % 8u, gl_LocalInvocationID.x / 8u);
    bool inside = px.x < pc.width && px.y < pc.height;
    uint pixel = px.y * pc.width + px.x;
    // The tile of the nearest pixel in the image: the same for the whole
    // subgroup (an 8x8 block lies in one tile, tiles being multiples of 8).
    uvec2 at = min(px, uvec2(pc.width - 1u, pc.height - 1u));
    uint tile = (at.y / pc.tile) * pc.tiles_x + at.x / pc.tile;
    uint start = tile_start[tile];
    uint end = max(min(tile_end[tile], pc.pairs), start);   // bounded even for a corrupt table
    uint mine_next = start;
    vec2 s = vec2(0.0);
    if (pc.pass > 0u && inside) {
        mine_next = next_pair[pixel];
        s = samples[pixel];
    }
    // Invocations outside the image still take part in the subgroup's rounds
    // (their reads serve the others) but keep nothing; the subgroup's pixels
    // share one list and advance together.
    bool keeps = inside && mine_next != DONE;
    uint j = subgroupMin(keeps ? mine_next : DONE);
    if (j == DONE) return;
    j = clamp(j, start, end);
    vec2 d = pixel_size();
    vec2 c = pc.window.xz + (vec2(px) + 0.5) * d;
    // Rounds of one pair per invocation: each reads its pair's particle (one
    // gather per quantity for the subgroup), then every invocation takes
    // each of them in turn by shuffle and adds it to its own pixel. The
    // rounds a pass may run: its budget over the iterations each spends.
    uint size = gl_SubgroupSize;
    uint rounds = min((end - j + size - 1u) / size, max(pc.budget / (size + 2u), 1u));
    for (uint n = 0u; n < rounds; ++n, j += size) {
        uint mine = j + gl_SubgroupInvocationID;
        // (u, v, w, 1 / h^2) and q: 1 / h^2 once per pair, not per test;
        // past the list's end 0, so u = 0 < 1 but the weight is 0 (w = 0).
        vec4 p = vec4(0.0);
        float q = 0.0;
        if (mine < end) {
            p = texelFetch(sorted_pos_h, int(mine));
            p.w = 1.0 / (p.w * p.w);
            q = texelFetch(sorted_q, int(mine)).x;
        }
        for (uint k = 0u; k < size; ++k) {
            vec4 pk = subgroupShuffle(p, k);
            float qk = subgroupShuffle(q, k);
            vec2 r = c - pk.xy;
            float u = dot(r, r) * pk.w;
            if (u < 1.0) {
                float wy = pk.z * column_weight(u, pk.w);
                s += vec2(wy * qk, wy);
            }
        }
    }
    j = min(j, end);
    if (!keeps) return;
    samples[pixel] = s;
    bool finished = j >= end;
    next_pair[pixel] = finished ? DONE : j;
    if (!finished) atomicAdd(unfinished[pc.pass], 1u);
}
