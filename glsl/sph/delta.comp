#version 460
// PBF step 3b: each particle's position correction from its own and its
// neighbours' multipliers, with the tensile correction s_corr = -k (W / W(0.2 h))^4
// (k in lambda's units) that keeps free surfaces from clumping; a wall
// pushes by the particle's own multiplier. Kinematic (inflow) particles take
// none. CPU twin: src/sim/sph.rs (delta).
#include "common.glsl"
layout(local_size_x = 256) in;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.slots) return;
    vec4 xi = pred[i];
    if (!(xi.w > 0.0)) return;
    if (inflow_zone(pos_h[i].xyz) >= 0) { delta[i] = vec4(0.0); return; }
    float rest = sph.fluid.x;
    float lambda_i = lambda_density[i].x;
    vec3 dp = vec3(0.0);
    FOR_EACH_NEIGHBOUR(i, {
        vec4 xj = pred[j];
        vec3 r = xi.xyz - xj.xyz;
        float h = 0.5 * (xi.w + xj.w);
        float d2 = dot(r, r);
        if (d2 < h * h && d2 > 0.0) {
            float d = sqrt(d2);
            float ratio = sph_w(d, h) / sph_w(0.2 * h, h);
            float ratio2 = ratio * ratio;
            float corr = -sph.limits.z * ratio2 * ratio2;
            dp += (mass[j] / rest * (lambda_i + lambda_density[j].x + corr) * sph_dw(d, h) / d) * r;
        }
    })
    for (uint s = 0u; s < sph.counts.x; ++s) {
        vec3 n;
        float d = solid_distance(solids[s], xi.xyz, n);
        if (d < xi.w) dp -= lambda_i * wall_kernel(d, xi.w).y * n;
    }
    delta[i] = vec4(dp, 0.0);
}
