#version 460
// PBF step 3a, once per constraint iteration: the density at the predicted
// positions (walls add the share of the kernel they cover, at rest density)
// and the constraint's Lagrange multiplier lambda = -C / (sum |grad C|^2 + eps),
// C = max(rho / rho0 - 1, 0) (unilateral: a free surface may expand).
// CPU twin: src/sim/sph.rs (lambda).
#include "common.glsl"
layout(local_size_x = 256) in;

void main() {
    uint i = gl_GlobalInvocationID.x;
    bool live = i < pc.slots && pred[i].w > 0.0;
    float compression = 0.0;
    if (live) {
        vec4 xi = pred[i];
        float rest = sph.fluid.x;
        float rho = 0.0;
        vec3 grad_i = vec3(0.0);
        float sum_sq = 0.0;
        rho += mass[i] * sph_w(0.0, xi.w);
        FOR_EACH_NEIGHBOUR(i, {
            vec4 xj = pred[j];
            vec3 r = xi.xyz - xj.xyz;
            float h = 0.5 * (xi.w + xj.w);
            float d2 = dot(r, r);
            if (d2 < h * h) {
                float d = sqrt(d2);
                rho += mass[j] * sph_w(d, h);
                if (d > 0.0) {
                    vec3 g = (mass[j] / rest * sph_dw(d, h) / d) * r;
                    grad_i += g;
                    sum_sq += dot(g, g);
                }
            }
        })
        for (uint s = 0u; s < sph.counts.x; ++s) {
            vec3 n;
            float d = solid_distance(solids[s], xi.xyz, n);
            if (d < xi.w) {
                vec2 wk = wall_kernel(d, xi.w);
                rho += rest * wk.x;
                grad_i -= wk.y * n;
            }
        }
        float c = max(rho / rest - 1.0, 0.0);
        compression = c;
        sum_sq += dot(grad_i, grad_i);
        lambda_density[i] = vec2(-c / (sum_sq + sph.fluid.y), rho);
    }
    if (pc.last != 0u) {
        float worst = subgroupMax(compression);
        if (subgroupElect() && worst > 0.0) atomicMax(status.maxima.y, floatBitsToUint(worst));
        // The mean, as an integer sum so that it does not depend on the order of the adds.
        uint total = subgroupAdd(uint(round(min(compression, 1.0) * 1.0e5)));
        if (subgroupElect() && total > 0u) atomicAdd(status.removed.w, total);
    }
}
