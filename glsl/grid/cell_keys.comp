#version 460
// Sort keys of the basic grid: each particle's cell slot, with its index as value.
// CPU twin: src/grid.rs (grid_cell_keys).
#include "cell.glsl"

layout(local_size_x = 256) in;

layout(std430, set = 0, binding = 0) readonly buffer Particles { vec4 pos_h[]; };
layout(std430, set = 0, binding = 1) readonly buffer GridBuf { GridParams grid; };
layout(std430, set = 0, binding = 2) writeonly buffer Keys { uint keys[]; };
layout(std430, set = 0, binding = 3) writeonly buffer Values { uint values[]; };

layout(push_constant) uniform Push {
    uint count;
} pc;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.count) return;
    GridParams g = grid;
    ivec3 c = clamp(grid_cell_unclamped(pos_h[i].xyz, g), ivec3(0), ivec3(g.dims_mask.xyz) - 1);
    keys[i] = grid_slot(c, g);
    values[i] = i;
}
