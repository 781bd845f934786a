#version 460
// Sort keys of the basic grid: each particle's cell slot, with its index as value.
// CPU twin: src/render/grid.rs (grid_cell_keys).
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
    vec4 p = pos_h[i];
    ivec3 c = clamp(grid_cell_unclamped(p.xyz, g), ivec3(0), ivec3(g.dims_mask.xyz) - 1);
    // An empty slot (h <= 0) sorts behind every cell: key = table size, one bit above the slots.
    keys[i] = p.w > 0.0 ? grid_slot(c, g) : g.dims_mask.w + 1u;
    values[i] = i;
}
