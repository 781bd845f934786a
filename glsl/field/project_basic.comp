#version 460
// `topocast project`: the column integral sum_i V_i q_i Y_i(r_perp) and its
// weight sum_i V_i Y_i at each pixel centre of the view along one axis.
// The host uploads the particles with their coordinate on that axis set to
// zero, so the basic uniform grid's 27-cell gather at (pixel, 0) visits the
// 3 x 3 columns of cells round the pixel's line of sight and its squared
// distance to a particle is r_perp^2. Y is the kernel integrated along the
// line, read from a table in u = r_perp^2 / h^2 (src/data/field.rs,
// ColumnKernel, which holds norm * F(u)). Writes (numerator, denominator).
// CPU twin: src/render/projection.rs (project_reference, in f64).
// Resumable as field/sample_basic.comp.
#include "shared/types.glsl"

layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer GridBuf { GridParams grid; };
layout(std430, set = 0, binding = 1) readonly buffer CellStart { uint cell_start[]; };
layout(std430, set = 0, binding = 2) readonly buffer CellEnd { uint cell_end[]; };
layout(set = 0, binding = 3) uniform samplerBuffer sorted_pos_h;    // xyz (axis coordinate 0), h
layout(set = 0, binding = 4) uniform samplerBuffer sorted_value;    // q_i
layout(set = 0, binding = 5) uniform samplerBuffer sorted_volume;   // the weight w_i
layout(set = 0, binding = 6) uniform samplerBuffer column_table;    // norm * F(u), INTERVALS + 1 texels
layout(std430, set = 0, binding = 7) buffer Samples { vec2 samples[]; };   // also the sums between passes
// Per pixel: x: next cell, y: next particle, z: 1 while unfinished.
layout(std430, set = 0, binding = 8) buffer SampleState { uvec4 sample_state[]; };
// Per pass: pixels it left unfinished.
layout(std430, set = 0, binding = 9) buffer Unfinished { uint unfinished[]; };

layout(push_constant) uniform Push {
    vec4 window;   // xmin, xmax, ymin, ymax on the image axes
    uint count;
    uint width;
    uint height;
    uint axis;      // the line of sight: 0 x, 1 y, 2 z
    uint intervals; // the table's steps in u
    uint pass;
    uint budget;
} pc;

// Y(r_perp, h): the table at u = d2 / h^2, linearly interpolated, over h^2.
float column_weight(float d2, float h) {
    float x = min(d2 / (h * h), 1.0) * float(pc.intervals);
    float i = min(floor(x), float(pc.intervals - 1u));
    float f = x - i;
    float a = texelFetch(column_table, int(i)).x;
    float b = texelFetch(column_table, int(i) + 1).x;
    return mix(a, b, f) / (h * h);
}

#define GRID_COLUMN
#include "field/grid_gather.glsl"

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.width * pc.height) return;
    uvec4 st = pc.pass == 0u ? uvec4(0u, NO_PARTICLE, 1u, 0u) : sample_state[i];
    if (st.z == 0u) return;
    vec2 s = pc.pass == 0u ? vec2(0.0) : samples[i];
    // The pixel centre on the image axes (the other two in cyclic order).
    uint px = i % pc.width, py = i / pc.width;
    float u = pc.window.x + (float(px) + 0.5) * ((pc.window.y - pc.window.x) / float(pc.width));
    float v = pc.window.z + (float(py) + 0.5) * ((pc.window.w - pc.window.z) / float(pc.height));
    vec3 x = vec3(0.0);
    x[(pc.axis + 1u) % 3u] = u;
    x[(pc.axis + 2u) % 3u] = v;
    uint spent = 0u;
    bool finished = grid_gather_resume(x, grid, 0u, 0u, pc.count, pc.budget, st.x, st.y, s.x, s.y, spent);
    samples[i] = s;
    sample_state[i] = uvec4(st.x, st.y, finished ? 0u : 1u, 0u);
    if (!finished) atomicAdd(unfinished[pc.pass], 1u);
}
