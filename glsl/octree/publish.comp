#version 460
// Copies a count the GPU computed (a scan total) into the counters block,
// times `multiplier`, clamped to `capacity`; raises `overflow_bit` if it did not fit.
#include "common.glsl"
layout(local_size_x = 1) in;

layout(std430, set = 0, binding = 0) readonly buffer Source { uint source[]; };
layout(std430, set = 0, binding = 1) buffer Counters { uint counters[]; };

layout(push_constant) uniform Push {
    uint source_index;
    uint counter;
    uint multiplier;
    uint capacity;
    uint overflow_bit;
} pc;

void main() {
    uint n = source[pc.source_index] * pc.multiplier;
    if (n > pc.capacity) atomicOr(counters[C_OVERFLOW], pc.overflow_bit);
    counters[pc.counter] = min(n, pc.capacity);
    counters[C_RAW + pc.counter] = n;   // unclamped, so the host can grow the buffer to fit
}
