#version 460
// After the sort by brick: where each brick's run of pairs starts and ends.
// CPU twin: src/render/lattice.rs (the lists of Bricks).
layout(local_size_x = 256) in;

layout(std430, set = 0, binding = 0) readonly buffer Keys { uint keys[]; };
layout(std430, set = 0, binding = 1) writeonly buffer BrickStart { uint brick_start[]; };
layout(std430, set = 0, binding = 2) writeonly buffer BrickEnd { uint brick_end[]; };

layout(push_constant) uniform Push {
    uint pairs;
    uint bricks;
} pc;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.pairs) return;
    uint key = keys[i];
    if (key >= pc.bricks) return;
    if (i == 0u || keys[i - 1u] != key) brick_start[key] = i;
    if (i + 1u == pc.pairs || keys[i + 1u] != key) brick_end[key] = i + 1u;
}
