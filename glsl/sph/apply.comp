#version 460
// PBF step 3c: apply the iteration's corrections (Jacobi), staying out of solids.
// CPU twin: src/sim/sph.rs (apply).
#include "common.glsl"
layout(local_size_x = 256) in;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.slots) return;
    vec4 x = pred[i];
    if (!(x.w > 0.0)) return;
    pred[i] = vec4(keep_out_of_solids(x.xyz + delta[i].xyz), x.w);
}
