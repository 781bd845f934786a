#version 460
// Embedding: the per-particle columns a host does not supply, as
// GpuParticles::upload fills them for a set without mass and density:
// volume 1 (plain Shepard weights) and LOD weight h^3 (a volume).
// CPU twin: src/render/grid.rs (GpuParticles::upload).
layout(local_size_x = 256) in;

layout(std430, set = 0, binding = 0) readonly buffer Particles { vec4 pos_h[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Volumes { float volume[]; };
layout(std430, set = 0, binding = 2) writeonly buffer Masses { float mass[]; };

layout(push_constant) uniform Push {
    uint count;
} pc;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.count) return;
    float h = pos_h[i].w;
    volume[i] = 1.0;
    mass[i] = h * h * h;
}
