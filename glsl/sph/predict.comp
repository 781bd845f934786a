#version 460
// PBF step 1: external forces and the predicted position. Particles in an
// inflow zone move at the zone's velocity (they are kinematic: they push the
// fluid and take no correction). CPU twin: src/sph.rs (predict).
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
    vel[i] = vec4(v, 0.0);
    pred[i] = vec4(keep_out_of_solids(p.xyz + dt * v), p.w);
}
