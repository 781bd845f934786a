#version 460
// PBF step 5: XSPH viscosity (v_i += c sum V_j (v_j - v_i) W) and the
// concentration's diffusion rate (Cleary and Monaghan:
// dC_i/dt = sum V_j 2 D (C_i - C_j) r dW/dr / (r^2 + 0.01 (h/2)^2)), V_j = m_j / rho_j.
// CPU twin: src/sim/sph.rs (viscosity).
#include "common.glsl"
layout(local_size_x = 256) in;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.slots) return;
    vec4 xi = pred[i];
    if (!(xi.w > 0.0)) return;
    vec3 vi = vel[i].xyz;
    float ci = value[i];
    float diffusion = sph.fluid.w;
    vec3 dv = vec3(0.0);
    float rate = 0.0;
    FOR_EACH_NEIGHBOUR(i, {
        vec4 xj = pred[j];
        vec3 r = xi.xyz - xj.xyz;
        float h = 0.5 * (xi.w + xj.w);
        float d2 = dot(r, r);
        if (d2 < h * h && j != i) {
            float d = sqrt(d2);
            float vj = mass[j] / lambda_density[j].y;
            dv += vj * sph_w(d, h) * (vel[j].xyz - vi);
            rate += vj * 2.0 * diffusion * (ci - value[j]) * d * sph_dw(d, h) / (d2 + 0.0025 * h * h);
        }
    })
    bool kinematic = inflow_zone(pos_h[i].xyz) >= 0;
    vel_out[i] = vec4(kinematic ? vi : vi + sph.fluid.z * dv, 0.0);
    value_rate[i] = rate;
}
