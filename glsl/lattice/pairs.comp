#version 460
// Binning step 2: each particle writes one (brick, particle) pair per brick
// of its box, from its scanned offset, so the pairs lie in particle order
// and the stable sort by brick keeps that order in each brick's list (the
// sums are deterministic). See lattice/common.glsl.
#include "lattice/common.glsl"

layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer PosH { vec4 pos_h[]; };
layout(std430, set = 0, binding = 1) readonly buffer Offsets { uint offsets[]; };
layout(std430, set = 0, binding = 2) writeonly buffer Keys { uint keys[]; };
layout(std430, set = 0, binding = 3) writeonly buffer Order { uint order[]; };

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.dims.w) return;
    vec4 p = pos_h[i];
    uvec3 lo, hi;
    if (!brick_box(p.xyz, p.w, lo, hi)) return;
    uint at = offsets[i];
    // At most the lattice's bricks (host-bounded) iterations per particle.
    for (uint z = lo.z; z <= hi.z; ++z) {
        for (uint y = lo.y; y <= hi.y; ++y) {
            for (uint x = lo.x; x <= hi.x; ++x) {
                if (at >= pc.bricks.w) return;   // never past the buffers, whatever the input
                keys[at] = (z * pc.bricks.x + y) * pc.brick.w + x;
                order[at] = i;
                ++at;
            }
        }
    }
}
