#version 460
// Sizes an exclusive scan from a count the GPU computed: per level the
// element count and the indirect dispatch arguments. Levels past the top
// (single-block) one get zero workgroups.
#include "shared/types.glsl"
layout(local_size_x = 1) in;

layout(std430, set = 0, binding = 0) readonly buffer Source { uint source[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Control { ScanControl control; };

layout(push_constant) uniform Push {
    uint source_index;   // the count is source[source_index]
    uint capacity;       // elements the scan's buffers hold; larger counts are clamped
} pc;

const uint BLOCK = 1024u;

void main() {
    uint n = min(source[pc.source_index], pc.capacity);
    control.total = uvec4(0u);
    for (uint l = 0u; l < SCAN_MAX_LEVELS; ++l) {
        uint blocks = (n + BLOCK - 1u) / BLOCK;
        control.levels[l].count = uvec4(n, 0u, 0u, 0u);
        control.levels[l].scan_groups = uvec4(blocks, 1u, 1u, 0u);
        control.levels[l].add_groups = uvec4(blocks > 1u ? blocks : 0u, 1u, 1u, 0u);
        n = blocks > 1u ? blocks : 0u;
    }
}
