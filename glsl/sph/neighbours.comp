#version 460
// PBF step 2b: each particle's neighbour list for the step, from the grid
// built over the predicted positions: every other particle within
// NEIGHBOUR_MARGIN x h_ij, at most counts.w (a longer list is cut and counted).
// CPU twin: src/sim/sph.rs (neighbours).
#include "common.glsl"
layout(local_size_x = 256) in;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.slots) return;
    vec4 xi = pred[i];
    if (!(xi.w > 0.0)) { neighbour_count[i] = 0u; return; }
    uint base = i * sph.counts.w;
    uint n = 0u;
    bool full = false;
    FOR_EACH_CANDIDATE(xi.xyz, {
        vec4 xj = pred[j];
        vec3 r = xi.xyz - xj.xyz;
        float h = NEIGHBOUR_MARGIN * 0.5 * (xi.w + xj.w);
        if (j != i && dot(r, r) < h * h) {
            if (n < sph.counts.w) { neighbour_list[base + n] = j; ++n; }
            else full = true;
        }
    })
    neighbour_count[i] = n;
    if (full) atomicAdd(status.removed.z, 1u);
}
