#version 460
// Compaction, pass 1: 1 for every live slot (h > 0), 0 for an empty one; an
// exclusive scan then gives each live particle its new slot.
// CPU twin: the live-slot filter of Simulation::read_particles (tests/sph.rs).
#include "common.glsl"
layout(local_size_x = 256) in;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.slots) return;
    compact_offset[i] = pos_h[i].w > 0.0 ? 1u : 0u;
}
