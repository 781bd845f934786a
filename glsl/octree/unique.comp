#version 460
// Step 4: unique keys of a sorted array. Pass `write == 0` flags the first of
// each run of equal (valid) keys; after a scan of the flags, pass `write == 1`
// writes each unique key and where its run starts.
// CPU twin: src/octree/cpu.rs (unique).
#include "common.glsl"
layout(local_size_x = 256) in;

layout(std430, set = 0, binding = 0) readonly buffer Keys { uint keys[]; };
layout(std430, set = 0, binding = 1) buffer UniqueFlags { uint flags[]; };
layout(std430, set = 0, binding = 2) writeonly buffer UniqueKeys { uint unique_keys[]; };
layout(std430, set = 0, binding = 3) writeonly buffer UniqueStart { uint unique_start[]; };
layout(std430, set = 0, binding = 4) readonly buffer Counters { uint counters[]; };

layout(push_constant) uniform Push {
    uint write;
    uint count_counter;   // counters[] index of the sorted array's length
    uint capacity;        // unique entries the output holds
} pc;

void main() {
    uint j = gl_GlobalInvocationID.x;
    uint n = counters[pc.count_counter];
    if (j >= n) return;
    uint key = keys[j];
    bool first = key != INVALID_KEY && (j == 0u || keys[j - 1u] != key);
    if (pc.write == 0u) {
        flags[j] = first ? 1u : 0u;
    } else if (first) {
        uint u = flags[j];
        if (u < pc.capacity) {
            unique_keys[u] = key;
            unique_start[u] = j;
        }
    }
}
