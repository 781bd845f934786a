// The SPH kernels of eq. (1), with compact support h (zero for r >= h).
// CPU twin: src/field.rs (Kernel::weight). Constants as in guides/facts.md.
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

#endif
