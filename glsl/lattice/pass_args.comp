#version 460
// A later gather pass's indirect dispatch (pass > 0): every listed block
// (lattice/dispatch.comp) where the pass before left points unfinished,
// else none. A pass with nothing left would still launch every block, and
// on lavapipe 7 such passes took 55-75 % of a slice's or grid's cast.
layout(local_size_x = 1) in;

layout(std430, set = 0, binding = 0) readonly buffer Dispatch { uvec4 dispatch_args; };
layout(std430, set = 0, binding = 1) readonly buffer Unfinished { uint unfinished[]; };
layout(std430, set = 0, binding = 2) writeonly buffer PassArgs { uvec4 pass_args[]; };

layout(push_constant) uniform Push {
    uint pass;
} pc;

void main() {
    bool left = pc.pass > 0u && unfinished[pc.pass - 1u] > 0u;
    pass_args[pc.pass] = left ? uvec4(dispatch_args.xyz, 0u) : uvec4(0u, 1u, 1u, 0u);
}
