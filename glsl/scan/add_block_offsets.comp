#version 460
// Exclusive prefix sum, pass 2: adds each block's scanned total to its elements.
#include "shared/types.glsl"
layout(local_size_x = 256) in;
const uint BLOCK = 1024u;

layout(std430, set = 0, binding = 0) buffer Data { uint data[]; };
layout(std430, set = 0, binding = 1) readonly buffer Offsets { uint offsets[]; };
layout(std430, set = 0, binding = 2) readonly buffer Control { ScanControl control; };

layout(push_constant) uniform Push {
    uint level;
} pc;

void main() {
    uint count = control.levels[pc.level].count.x;
    uint block = gl_WorkGroupID.x;
    uint add = offsets[block];
    for (uint k = gl_LocalInvocationIndex; k < BLOCK; k += gl_WorkGroupSize.x) {
        uint i = block * BLOCK + k;
        if (i < count) data[i] += add;
    }
}
