#version 460
// Sizes a radix sort from a count the GPU computed (or the host wrote).
#include "shared/types.glsl"
layout(local_size_x = 1) in;

layout(std430, set = 0, binding = 0) readonly buffer Source { uint source[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Control { SortControl control; };

layout(push_constant) uniform Push {
    uint source_index;
    uint capacity;
    uint tile;
    uint radix;
} pc;

void main() {
    uint n = min(source[pc.source_index], pc.capacity);
    uint tiles = (n + pc.tile - 1u) / pc.tile;
    control.count = uvec4(n, tiles, tiles * pc.radix, 0u);
    // Even a single pair goes through the passes: the ping-pong parity must hold.
    control.groups = uvec4(tiles, 1u, 1u, 0u);
}
