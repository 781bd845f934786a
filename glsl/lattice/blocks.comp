#version 460
// The gather's workgroups: one per block (lattice_block) whose brick holds any
// pair, listed here and counted in the dispatch buffer's w (then turned into
// the indirect dispatch by lattice/dispatch.comp). Empty space launches nothing: on lavapipe every launched
// workgroup costs tens of microseconds even when it has no work. The list's
// order varies from run to run; each block writes only its own points, so
// the sums do not. See lattice/common.glsl.
#include "lattice/common.glsl"

layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer BrickStart { uint brick_start[]; };
layout(std430, set = 0, binding = 1) readonly buffer BrickEnd { uint brick_end[]; };
layout(std430, set = 0, binding = 2) buffer Dispatch { uvec4 dispatch_args; };   // w: blocks listed
layout(std430, set = 0, binding = 3) writeonly buffer Blocks { uint blocks[]; };

void main() {
    uvec3 block = lattice_block();
    uvec3 grid = (pc.dims.xyz + block - 1u) / block;
    uint id = gl_GlobalInvocationID.x;
    if (id >= grid.x * grid.y * grid.z) return;
    uvec3 b = uvec3(id % grid.x, (id / grid.x) % grid.y, id / (grid.x * grid.y));
    uvec3 brick = (b * block) / pc.brick.xyz;
    uint k = (brick.z * pc.bricks.x + brick.y) * pc.brick.w + brick.x;
    if (brick_end[k] > brick_start[k]) blocks[atomicAdd(dispatch_args.w, 1u)] = id;
}
