// The SPH kernels of eq. (1), with compact support h (zero for r >= h), as
// norm / h^3 * shape(q), q = r / h. CPU twin: src/data/field.rs
// (Kernel::norm, Kernel::shape, Kernel::weight), whose table gives each
// formula. Constants as in guides/facts.md.
#ifndef TOPOCAST_KERNELS_GLSL
#define TOPOCAST_KERNELS_GLSL

const uint KERNEL_WENDLAND_C2 = 0u;
const uint KERNEL_CUBIC_SPLINE = 1u;
const uint KERNEL_QUARTIC_SPLINE = 2u;
const uint KERNEL_QUINTIC_SPLINE = 3u;
const uint KERNEL_WENDLAND_C4 = 4u;
const uint KERNEL_WENDLAND_C6 = 5u;
const float PI = 3.14159265358979323846;

// Callers that know the kernel ahead (a specialization constant) fold the
// norm and 1 / h^3 into each particle's factors once.
float kernel_norm(uint kernel) {
    if (kernel == KERNEL_CUBIC_SPLINE) return 8.0 / PI;
    if (kernel == KERNEL_QUARTIC_SPLINE) return 15.625 / (20.0 * PI);
    if (kernel == KERNEL_QUINTIC_SPLINE) return 27.0 / (120.0 * PI);
    if (kernel == KERNEL_WENDLAND_C4) return 495.0 / (32.0 * PI);
    if (kernel == KERNEL_WENDLAND_C6) return 1365.0 / (64.0 * PI);
    return 21.0 / (2.0 * PI);
}

// shape(q): zero for q >= 1 (every branch clamps its bases at zero).
float kernel_shape(uint kernel, float q) {
    // q beyond the support (even infinite: a pair far off the ray) is 1, so
    // that no polynomial factor of it overflows into 0 * inf = NaN.
    q = min(q, 1.0);
    float t = 1.0 - q;
    float t2 = t * t;
    float t4 = t2 * t2;
    switch (kernel) {
    case KERNEL_CUBIC_SPLINE:
        return q < 0.5 ? 1.0 - 6.0 * q * q + 6.0 * q * q * q : 2.0 * t2 * t;
    case KERNEL_QUARTIC_SPLINE: {
        float s = 2.5 * q;
        float a = max(2.5 - s, 0.0), b = max(1.5 - s, 0.0), c = max(0.5 - s, 0.0);
        a *= a; b *= b; c *= c;
        return a * a - 5.0 * b * b + 10.0 * c * c;
    }
    case KERNEL_QUINTIC_SPLINE: {
        float s = 3.0 * q;
        float a = max(3.0 - s, 0.0), b = max(2.0 - s, 0.0), c = max(1.0 - s, 0.0);
        float a2 = a * a, b2 = b * b, c2 = c * c;
        return a2 * a2 * a - 6.0 * b2 * b2 * b + 15.0 * c2 * c2 * c;
    }
    case KERNEL_WENDLAND_C4:
        return t4 * t2 * (1.0 + 6.0 * q + 35.0 / 3.0 * q * q);
    case KERNEL_WENDLAND_C6:
        return t4 * t4 * (1.0 + 8.0 * q + 25.0 * q * q + 32.0 * q * q * q);
    default:
        return t4 * (1.0 + 4.0 * q);
    }
}

// shape(sqrt(u)) for 0 <= u <= 1, for callers that hold u = q^2: the cubic
// spline's inner piece 1 - 6 q^2 + 6 q^3 is 1 - 6 u (1 - q), four
// operations fewer (on lavapipe 0.85 of a lattice gather's time).
float kernel_shape_u(uint kernel, float u) {
    float q = sqrt(u);
    if (kernel == KERNEL_CUBIC_SPLINE) {
        float t = 1.0 - q;
        return u < 0.25 ? 1.0 - 6.0 * u * t : 2.0 * (t * t) * t;
    }
    return kernel_shape(kernel, q);
}

// Weight of a particle with support h at squared distance d2.
float kernel_weight(uint kernel, float d2, float h) {
    float q = sqrt(d2) / h;
    if (q >= 1.0) return 0.0;
    return kernel_norm(kernel) / (h * h * h) * kernel_shape(kernel, q);
}

#endif
