#version 460
// Compaction, pass 2: each live particle's persistent state (position and h,
// velocity, concentration, mass, volume) to its scanned slot, in order, so the
// run's later steps dispatch over live particles only. The host copies the
// compacted arrays back. CPU twin: the live-slot filter of
// Simulation::read_particles (tests/sph.rs).
#include "common.glsl"
layout(local_size_x = 256) in;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.slots) return;
    vec4 p = pos_h[i];
    if (!(p.w > 0.0)) return;
    uint dst = compact_offset[i];
    compact_pos_h[dst] = p;
    compact_vel[dst] = vel[i];
    compact_value[dst] = value[i];
    compact_mass[dst] = mass[i];
    compact_volume[dst] = volume[i];
}
