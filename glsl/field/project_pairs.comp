#version 460
// `topocast project`, binning step 2: each particle writes one (tile,
// particle) pair per tile of its rectangle, from its scanned offset, so the
// pairs lie in particle order and the stable sort by tile keeps that order
// within each tile's list (deterministic sums).
#include "field/project_common.glsl"

layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer PosH { vec4 pos_h[]; };
layout(std430, set = 0, binding = 1) readonly buffer Offsets { uint offsets[]; };
layout(std430, set = 0, binding = 2) writeonly buffer Keys { uint keys[]; };
layout(std430, set = 0, binding = 3) writeonly buffer Order { uint order[]; };

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.count) return;
    vec4 p = pos_h[i];
    ivec4 r = tile_rect(p.xy, p.w);
    if (r.x > r.z) return;
    uint at = offsets[i];
    // At most tiles_x * tiles_y (<= 16384, host-checked) iterations: bounded.
    for (int ty = r.y; ty <= r.w; ++ty) {
        for (int tx = r.x; tx <= r.z; ++tx) {
            if (at >= pc.pairs) return;   // never past the buffers, whatever the input
            keys[at] = uint(ty) * pc.tiles_x + uint(tx);
            order[at] = i;
            ++at;
        }
    }
}
