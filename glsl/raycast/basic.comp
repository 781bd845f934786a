#version 460
// The basic raycaster (Table 1's last column): one invocation per ray, each
// sample gathers its neighbours through the uniform grid. No octree, no caches.
// CPU twin: src/render/reference.rs (the same model in f64).
//
// Resumable, as tc is: lavapipe ends a shader's loops once their iterations
// together reach 65535 per SIMD batch, and a dense cell or a long ray needs
// more. A pass spends at most `budget` iterations per batch, counted as the
// batch spends them (a loop runs while any lane needs it: subgroup maxima),
// then every ray saves where it is (mid-sample if need be) and the next pass,
// an indirect dispatch over the 8x8 tiles left unfinished, resumes it.
#extension GL_KHR_shader_subgroup_arithmetic : require
#include "shared/types.glsl"

layout(local_size_x = 8, local_size_y = 8) in;

layout(std430, set = 0, binding = 0) readonly buffer GridBuf { GridParams grid; };
layout(std430, set = 0, binding = 1) readonly buffer CellStart { uint cell_start[]; };
layout(std430, set = 0, binding = 2) readonly buffer CellEnd { uint cell_end[]; };
// The sorted particles as uniform texel buffers: a texel fetch is one vector
// gather, where a storage-buffer load is one access per invocation on lavapipe.
layout(set = 0, binding = 3) uniform samplerBuffer sorted_pos_h;    // xyz, h
layout(set = 0, binding = 4) uniform samplerBuffer sorted_value;
layout(set = 0, binding = 5) uniform samplerBuffer sorted_volume;
layout(std430, set = 0, binding = 6) readonly buffer BoundsBuf { Bounds bounds; };
layout(std430, set = 0, binding = 7) readonly buffer Params { RenderParams params; };
layout(set = 0, binding = 8) uniform samplerBuffer tf_table;   // the transfer function's RGBA entries
layout(std430, set = 0, binding = 9) buffer Image { vec4 image[]; };   // also the accumulator between passes
layout(std430, set = 0, binding = 10) buffer FlagsBuf { Flags flags; };
layout(std430, set = 0, binding = 11) buffer RayStates { BasicRay ray_state[]; };
// Per pass: (tiles left unfinished, 1, 1, 0), the next pass's indirect dispatch.
layout(std430, set = 0, binding = 12) buffer Unfinished { uvec4 unfinished[]; };
// Two lists of unfinished tiles: pass p appends to list p % 2, pass p + 1 runs it.
layout(std430, set = 0, binding = 13) buffer ActiveTiles { uint active_tiles[]; };

#include "shared/ray.glsl"
#include "shared/work.glsl"
#include "field/grid_gather.glsl"

layout(push_constant) uniform Push {
    uint count;
    uint pass;      // 0: every tile, from the start; > 0: the tiles pass - 1 left
    uint budget;    // loop iterations a pass may spend per SIMD batch
    uint tiles_x;
} pc;

shared uint tile_unfinished;

void main() {
    RenderParams p = params;
    uint tiles_y = (p.image.y + 7u) / 8u;
    uint tile_count = pc.tiles_x * tiles_y;
    uint tile = pc.pass == 0u ? gl_WorkGroupID.y * pc.tiles_x + gl_WorkGroupID.x
                              : active_tiles[((pc.pass - 1u) & 1u) * tile_count + gl_WorkGroupID.x];
    uvec2 pixel = uvec2(tile % pc.tiles_x, tile / pc.tiles_x) * 8u + gl_LocalInvocationID.xy;
    bool inside = pixel.x < p.image.x && pixel.y < p.image.y;
    uint ray = pixel.y * p.image.x + pixel.x;
    if (gl_LocalInvocationIndex == 0u) tile_unfinished = 0u;
    barrier();

    BasicRay st = BasicRay(uvec4(0u, 0u, NO_PARTICLE, 1u), vec4(0.0));
    if (pc.pass > 0u && inside) st = ray_state[ray];
    vec4 acc = (pc.pass > 0u && inside) ? image[ray] : vec4(0.0);
    bool live = inside && st.at.w != 0u;

    Bounds b = bounds;
    vec3 origin = camera_origin(p, pixel);
    vec3 dir = camera_ray(p, pixel);
    float step = p.up.w;
    float t_enter, t_exit;
    int k0 = 0;
    int k1 = -1;
    if (live && b.count.x > 0u && ray_box(origin, dir, b.lo.xyz, b.hi.xyz, t_enter, t_exit)) {
        k0 = int(ceil(t_enter / step));
        k1 = int(floor(t_exit / step));
        int max_steps = int(p.limits.x);
        if (k1 - k0 + 1 > max_steps) {
            if (pc.pass == 0u) atomicAdd(flags.ray_steps_exceeded, 1u);
            k1 = k0 + max_steps - 1;
        }
    }
    int k = pc.pass == 0u ? k0 : int(st.at.x);
    uint cell = st.at.y;
    uint next = st.at.z;
    float num = st.sums.x;
    float den = st.sums.y;
    bool done = !live || k > k1;

    GridParams g = grid;
    uint samples = 0u;
    uint spent = 0u;   // this pass's loop iterations, as the batch spends them
    for (uint guard = 0u; !done && guard < pc.budget; ++guard) {   // samples
        spent = subgroupMax(spent) + 2u;   // this iteration and, at the end, the loop's exit
        if (spent >= pc.budget) break;
        vec3 x = origin + (float(k) * step) * dir;
        if (!grid_gather_resume(x, g, p.image.z, p.image.w, pc.count, pc.budget, cell, next, num, den, spent)) break;
        if (den > 0.0) composite(p, p.image.w == 1u ? num : num / den, den, acc);
        ++samples;
        k += 1;
        cell = 0u;
        num = 0.0;
        den = 0.0;
        done = k > k1 || ray_opaque(acc);
    }

    // The safety net under the cost accounting: a batch lavapipe cut is reported.
    if (loop_limiter_fired(min(pc.budget, 2u) + 1u) && gl_SubgroupInvocationID == 0u) atomicAdd(flags.slab_loop_exceeded, 1u);
    // The gather is branchy: each test inside the support evaluates the kernel once.
    work_add_subgroup(WORK_CANDIDATE_TESTS, gather_tests);
    work_add_subgroup(WORK_USEFUL_PAIRS, gather_useful);
    work_add_subgroup(WORK_KERNEL_EVALUATIONS, gather_useful);
    work_add_subgroup(WORK_REFERENCES_READ, gather_visited);
    work_add_subgroup(WORK_SAMPLES, samples);
    if (gl_LocalInvocationIndex == 0u) work_add(WORK_BARRIERS, 2u);
    if (inside) {
        image[ray] = acc;
        ray_state[ray] = BasicRay(uvec4(uint(k), cell, next, done ? 0u : 1u), vec4(num, den, 0.0, 0.0));
        if (!done) atomicOr(tile_unfinished, 1u);
    }
    barrier();
    if (gl_LocalInvocationIndex == 0u && tile_unfinished != 0u)
        active_tiles[(pc.pass & 1u) * tile_count + atomicAdd(unfinished[pc.pass].x, 1u)] = tile;
}
