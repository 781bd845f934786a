#version 460
// The basic raycaster (Table 1's last column): one invocation per ray, each
// sample gathers its neighbours through the uniform grid. No octree, no caches.
// CPU twin: src/render/reference.rs (the same model in f64).
#include "shared/types.glsl"

layout(local_size_x = 8, local_size_y = 8) in;

layout(std430, set = 0, binding = 0) readonly buffer GridBuf { GridParams grid; };
layout(std430, set = 0, binding = 1) readonly buffer CellStart { uint cell_start[]; };
layout(std430, set = 0, binding = 2) readonly buffer CellEnd { uint cell_end[]; };
layout(std430, set = 0, binding = 3) readonly buffer SortedParticles { vec4 sorted_pos_h[]; };
layout(std430, set = 0, binding = 4) readonly buffer SortedValues { float sorted_value[]; };
layout(std430, set = 0, binding = 5) readonly buffer SortedVolumes { float sorted_volume[]; };
layout(std430, set = 0, binding = 6) readonly buffer BoundsBuf { Bounds bounds; };
layout(std430, set = 0, binding = 7) readonly buffer Params { RenderParams params; };
layout(std430, set = 0, binding = 8) readonly buffer TransferTable { vec4 tf_table[]; };
layout(std430, set = 0, binding = 9) writeonly buffer Image { vec4 image[]; };
layout(std430, set = 0, binding = 10) buffer FlagsBuf { Flags flags; };

#include "shared/ray.glsl"
#include "field/grid_gather.glsl"

layout(push_constant) uniform Push {
    uint count;
} pc;

void main() {
    RenderParams p = params;
    uvec2 pixel = gl_GlobalInvocationID.xy;
    if (pixel.x >= p.image.x || pixel.y >= p.image.y) return;
    vec4 acc = vec4(0.0);
    Bounds b = bounds;
    vec3 origin = p.eye.xyz;
    vec3 dir = camera_ray(p, pixel);
    float t_enter, t_exit;
    if (b.count.x > 0u && ray_box(origin, dir, b.lo.xyz, b.hi.xyz, t_enter, t_exit)) {
        float step = p.up.w;
        int k0 = int(ceil(t_enter / step));
        int k1 = int(floor(t_exit / step));
        int max_steps = int(p.limits.x);
        if (k1 - k0 + 1 > max_steps) {
            atomicAdd(flags.ray_steps_exceeded, 1u);
            k1 = k0 + max_steps - 1;
        }
        GridParams g = grid;
        uint iterations = 0u;
        for (int k = k0; k <= k1; ++k) {
            iterations += 1u;   // the sample loop's own iteration counts too
            vec3 x = origin + (float(k) * step) * dir;
            vec2 s = grid_gather(x, g, p.image.z, p.image.w, pc.count, iterations);
            if (iterations >= GATHER_BUDGET) break;
            if (s.y > 0.0) {
                composite(p, p.image.w == 1u ? s.x : s.x / s.y, s.y, acc);
                if (acc.a >= p.tf_domain.z) break;
            }
        }
        // A ray that ran out of its loop budget is cut there, and reported.
        if (iterations >= GATHER_BUDGET) atomicAdd(flags.slab_loop_exceeded, 1u);
    }
    image[pixel.y * p.image.x + pixel.x] = acc;
}
