#version 460
// PBF step 1: external forces and the predicted position. Particles in an
// inflow zone move at the zone's velocity (they are kinematic: they push the
// fluid and take no correction). A non-finite prediction removes the particle
// and flags the step. CPU twin: src/sim/sph.rs (predict).
#include "common.glsl"
layout(local_size_x = 256) in;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.slots) return;
    vec4 p = pos_h[i];
    if (!(p.w > 0.0)) { pred[i] = p; return; }
    float dt = sph.gravity_dt.w;
    vec3 v = vel[i].xyz;
    int zone = inflow_zone(p.xyz);
    if (zone >= 0) v = zones[zone].velocity.xyz;
    else v += dt * sph.gravity_dt.xyz;
    vec3 x = p.xyz + dt * v;
    if (any(isnan(x)) || any(isinf(x))) {
        // Stop here, before the neighbour grid reads it; the run stops after this frame.
        atomicMin(status.bad.x, pc.step);
        atomicOr(status.bad.y, 1u);
        pos_h[i] = vec4(0.0, 0.0, 0.0, -1.0);
        pred[i] = pos_h[i];
        return;
    }
    vel[i] = vec4(v, 0.0);
    pred[i] = vec4(keep_out_of_solids(x), p.w);
}
