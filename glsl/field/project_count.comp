#version 460
// `topocast project`, binning step 1: per particle, how many tiles its
// support's rectangle covers (then scanned into each particle's offset).
#include "field/project_common.glsl"

layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer PosH { vec4 pos_h[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Counts { uint counts[]; };

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.count) return;
    vec4 p = pos_h[i];
    ivec4 r = tile_rect(p.xy, p.w);
    counts[i] = r.x > r.z ? 0u : uint((r.z - r.x + 1) * (r.w - r.y + 1));
}
