#version 460
// After the sort: where each slot's run of particles starts and ends, and the
// particles themselves gathered in sorted order for coherent reads.
// CPU twin: src/render/grid.rs (grid_cell_ranges).
layout(local_size_x = 256) in;

layout(std430, set = 0, binding = 0) readonly buffer Keys { uint keys[]; };
layout(std430, set = 0, binding = 1) readonly buffer Order { uint order[]; };
layout(std430, set = 0, binding = 2) writeonly buffer CellStart { uint cell_start[]; };
layout(std430, set = 0, binding = 3) writeonly buffer CellEnd { uint cell_end[]; };
layout(std430, set = 0, binding = 4) readonly buffer Particles { vec4 pos_h[]; };
layout(std430, set = 0, binding = 5) readonly buffer Values { float value[]; };
layout(std430, set = 0, binding = 6) readonly buffer Volumes { float volume[]; };
layout(std430, set = 0, binding = 7) writeonly buffer SortedParticles { vec4 sorted_pos_h[]; };
layout(std430, set = 0, binding = 8) writeonly buffer SortedValues { float sorted_value[]; };
layout(std430, set = 0, binding = 9) writeonly buffer SortedVolumes { float sorted_volume[]; };

layout(push_constant) uniform Push {
    uint count;
    uint table_size;
} pc;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.count) return;
    uint key = keys[i];
    if (key < pc.table_size) {   // empty slots (key = table size) belong to no cell
        if (i == 0u || keys[i - 1u] != key) cell_start[key] = i;
        if (i + 1u == pc.count || keys[i + 1u] != key) cell_end[key] = i + 1u;
    }
    uint src = order[i];
    sorted_pos_h[i] = pos_h[src];
    sorted_value[i] = value[src];
    sorted_volume[i] = volume[src];
}
