// The SPH kernels of eq. (1), with compact support h (zero for r >= h).
// CPU twin: src/data/field.rs (Kernel::weight). Constants as in guides/facts.md.
#ifndef TOPOCAST_KERNELS_GLSL
#define TOPOCAST_KERNELS_GLSL

const uint KERNEL_WENDLAND_C2 = 0u;
const uint KERNEL_CUBIC_SPLINE = 1u;
const float PI = 3.14159265358979323846;

// Weight of a particle with support h at squared distance d2 (caller ensures d2 < h*h).
float kernel_weight(uint kernel, float d2, float h) {
    float q = sqrt(d2) / h;
    float inv_h3 = 1.0 / (h * h * h);
    if (q >= 1.0) return 0.0;
    if (kernel == KERNEL_CUBIC_SPLINE) {
        float c = 8.0 / PI * inv_h3;
        if (q < 0.5) return c * (1.0 - 6.0 * q * q + 6.0 * q * q * q);
        float t = 1.0 - q;
        return c * 2.0 * t * t * t;
    }
    float t = 1.0 - q;
    float t2 = t * t;
    return 21.0 / (2.0 * PI) * inv_h3 * t2 * t2 * (1.0 + 4.0 * q);
}

// The same weight from q = r / h and 1 / h^3, for callers that evaluate one
// particle at several points (zero for q >= 1, without a branch).
float kernel_weight_q(uint kernel, float q, float inv_h3) {
    float t = max(1.0 - q, 0.0);
    float t2 = t * t;
    float wendland = 21.0 / (2.0 * PI) * t2 * t2 * (1.0 + 4.0 * q);
    float cubic = 8.0 / PI * (q < 0.5 ? 1.0 - 6.0 * q * q + 6.0 * q * q * q : 2.0 * t2 * t);
    return (kernel == KERNEL_CUBIC_SPLINE ? cubic : wendland) * inv_h3;
}

// The kernel as norm / h^3 * shape(q): shape(q) is zero for q >= 1 without a
// branch, and callers that know the kernel ahead (a specialization constant)
// fold the norm and 1 / h^3 into each particle's factors once.
float kernel_norm(uint kernel) {
    return kernel == KERNEL_CUBIC_SPLINE ? 8.0 / PI : 21.0 / (2.0 * PI);
}
float kernel_shape(uint kernel, float q) {
    float t = max(1.0 - q, 0.0);
    float t2 = t * t;
    if (kernel == KERNEL_CUBIC_SPLINE) return q < 0.5 ? 1.0 - 6.0 * q * q + 6.0 * q * q * q : 2.0 * t2 * t;
    return t2 * t2 * (1.0 + 4.0 * q);
}

#endif
