#version 460
// PBF step 4: velocity from the corrected move (kinematic particles keep theirs).
// CPU twin: src/sim/sph.rs (velocity).
#include "common.glsl"
layout(local_size_x = 256) in;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.slots) return;
    vec4 x = pred[i];
    if (!(x.w > 0.0)) return;
    if (inflow_zone(pos_h[i].xyz) >= 0) return;
    vel[i] = vec4((x.xyz - pos_h[i].xyz) / sph.gravity_dt.w, 0.0);
}
