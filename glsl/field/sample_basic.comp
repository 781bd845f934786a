#version 460
// `topocast sample --method basic`: eq. (1) at given points through the basic
// grid, apart from any compositing. Writes (numerator, denominator).
#include "shared/types.glsl"

layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer GridBuf { GridParams grid; };
layout(std430, set = 0, binding = 1) readonly buffer CellStart { uint cell_start[]; };
layout(std430, set = 0, binding = 2) readonly buffer CellEnd { uint cell_end[]; };
layout(std430, set = 0, binding = 3) readonly buffer SortedParticles { vec4 sorted_pos_h[]; };
layout(std430, set = 0, binding = 4) readonly buffer SortedValues { float sorted_value[]; };
layout(std430, set = 0, binding = 5) readonly buffer SortedVolumes { float sorted_volume[]; };
layout(std430, set = 0, binding = 6) readonly buffer Points { vec4 points[]; };
layout(std430, set = 0, binding = 7) writeonly buffer Samples { vec2 samples[]; };

#include "field/grid_gather.glsl"

layout(push_constant) uniform Push {
    uint count;
    uint point_count;
    uint kernel;
    uint interpolant;
} pc;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.point_count) return;
    uint iterations = 0u;
    samples[i] = grid_gather(points[i].xyz, grid, pc.kernel, pc.interpolant, pc.count, iterations);
}
