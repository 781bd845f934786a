#version 460
// Emitters: one layer of new particles (the scene's spawn pattern) into the
// slots from `slots` on. CPU twin: src/sim/sph.rs (emit).
#include "common.glsl"
layout(local_size_x = 64) in;

void main() {
    uint k = gl_GlobalInvocationID.x;
    if (k >= pc.spawn) return;
    uint i = pc.slots + k;
    pos_h[i] = spawn_pos_h[k];
    pred[i] = spawn_pos_h[k];
    vel[i] = vec4(spawn_vel_value[k].xyz, 0.0);
    value[i] = spawn_vel_value[k].w;
    mass[i] = spawn_mass[k];
    volume[i] = spawn_mass[k] / sph.fluid.x;
    lambda_density[i] = vec2(0.0, sph.fluid.x);
}
