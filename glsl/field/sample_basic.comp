#version 460
// `topocast sample --method basic`: eq. (1) at given points through the basic
// grid, apart from any compositing. Writes (numerator, denominator).
// Resumable (field/grid_gather.glsl): a point whose gather spent the pass's
// loop budget saves where it is and the next pass goes on.
#include "shared/types.glsl"

layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer GridBuf { GridParams grid; };
layout(std430, set = 0, binding = 1) readonly buffer CellStart { uint cell_start[]; };
layout(std430, set = 0, binding = 2) readonly buffer CellEnd { uint cell_end[]; };
// The sorted particles as uniform texel buffers: a texel fetch is one vector
// gather, where a storage-buffer load is one access per invocation on lavapipe.
layout(set = 0, binding = 3) uniform samplerBuffer sorted_pos_h;    // xyz, h
layout(set = 0, binding = 4) uniform samplerBuffer sorted_value;
layout(set = 0, binding = 5) uniform samplerBuffer sorted_volume;
layout(std430, set = 0, binding = 6) readonly buffer Points { vec4 points[]; };
layout(std430, set = 0, binding = 7) buffer Samples { vec2 samples[]; };   // also the sums between passes
// Per point: x: next cell, y: next particle, z: 1 while unfinished.
layout(std430, set = 0, binding = 8) buffer SampleState { uvec4 sample_state[]; };
// Per pass: points it left unfinished.
layout(std430, set = 0, binding = 9) buffer Unfinished { uint unfinished[]; };

#include "field/grid_gather.glsl"

layout(push_constant) uniform Push {
    uint count;
    uint point_count;
    uint kernel;
    uint interpolant;
    uint pass;
    uint budget;
} pc;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.point_count) return;
    uvec4 st = pc.pass == 0u ? uvec4(0u, NO_PARTICLE, 1u, 0u) : sample_state[i];
    if (st.z == 0u) return;
    vec2 s = pc.pass == 0u ? vec2(0.0) : samples[i];
    uint spent = 0u;
    bool finished = grid_gather_resume(points[i].xyz, grid, pc.kernel, pc.interpolant, pc.count, pc.budget,
                                       st.x, st.y, s.x, s.y, spent);
    samples[i] = s;
    sample_state[i] = uvec4(st.x, st.y, finished ? 0u : 1u, 0u);
    if (!finished) atomicAdd(unfinished[pc.pass], 1u);
}
