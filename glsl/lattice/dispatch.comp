#version 460
// The gather's indirect dispatch from the blocks lattice/blocks.comp listed
// (count in w): rows of LIST_ROW workgroups, since a dispatch's x may not
// pass 65535 on every device.
layout(local_size_x = 1) in;

layout(std430, set = 0, binding = 0) buffer Dispatch { uvec4 dispatch_args; };

const uint LIST_ROW = 32768u;   // as lattice/gather.comp

void main() {
    uint n = dispatch_args.w;
    dispatch_args.xyz = n == 0u ? uvec3(0u, 1u, 1u) : uvec3(min(n, LIST_ROW), (n + LIST_ROW - 1u) / LIST_ROW, 1u);
}
