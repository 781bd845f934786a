#version 460
// PBF step 6: commit the step. The checks that stop a run: a non-finite value,
// or a particle faster than the time step allows (it would move past its
// neighbour cells); such a particle is removed so that the frame's tree and
// cast never read it. Sinks remove particles, so does leaving the domain
// (counted: no particle should). Inflow zones impose their concentration.
// CPU twin: src/sim/sph.rs (finalize).
#include "common.glsl"
layout(local_size_x = 256) in;

void main() {
    uint i = gl_GlobalInvocationID.x;
    float speed = 0.0;
    if (i < pc.slots && pred[i].w > 0.0) {
        float dt = sph.gravity_dt.w;
        vec4 x = pred[i];
        vec3 v = vel_out[i].xyz;
        float c = value[i] + dt * value_rate[i];
        int zone = inflow_zone(x.xyz);
        if (zone >= 0 && zones[zone].velocity.w >= 0.0) c = zones[zone].velocity.w;
        float rho = lambda_density[i].y;
        speed = length(v);
        bool finite = !any(isnan(x.xyz)) && !any(isinf(x.xyz)) && !any(isnan(v)) && !any(isinf(v))
            && !isnan(c) && !isinf(c);
        bool too_fast = speed * dt > sph.limits.x;
        bool remove = false;
        if (!finite || too_fast) {
            atomicMin(status.bad.x, pc.step);
            atomicOr(status.bad.y, (finite ? 0u : 1u) | (too_fast ? 2u : 0u));
            remove = true;
            speed = finite ? speed : 0.0;
        } else if (in_sink(x.xyz)) {
            atomicAdd(status.removed.y, 1u);
            remove = true;
        } else if (!in_box(x.xyz, sph.domain_lo, sph.domain_hi)) {
            atomicAdd(status.removed.x, 1u);
            remove = true;
        }
        if (remove) {
            pos_h[i] = vec4(finite ? x.xyz : vec3(0.0), -1.0);
            pred[i].w = -1.0;
        } else {
            pos_h[i] = x;
            vel[i] = vec4(v, 0.0);
            value[i] = c;
            volume[i] = rho > 0.0 ? mass[i] / rho : mass[i] / sph.fluid.x;
        }
    }
    float fastest = subgroupMax(speed);
    if (subgroupElect() && fastest > 0.0) atomicMax(status.maxima.x, floatBitsToUint(fastest));
}
