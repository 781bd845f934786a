#version 460
// Writes the VkDispatchIndirectCommand for a count the GPU computed:
// ceil(source[source_index] / per_group) workgroups along x.
layout(local_size_x = 1) in;

layout(std430, set = 0, binding = 0) readonly buffer Source { uint source[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Args { uint args[]; };

layout(push_constant) uniform Push {
    uint source_index;
    uint per_group;
    uint args_index;     // in uints; the command takes 3
    uint capacity;       // counts above it are clamped (the overflow flag says so elsewhere)
} pc;

void main() {
    uint n = min(source[pc.source_index], pc.capacity);
    args[pc.args_index] = (n + pc.per_group - 1u) / pc.per_group;
    args[pc.args_index + 1u] = 1u;
    args[pc.args_index + 2u] = 1u;
}
