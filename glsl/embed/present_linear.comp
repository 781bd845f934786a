#version 460
// Embedding: a frame's linear premultiplied RGBA (the raycasters' output
// buffer) copied into the host's rgba16f storage image (GENERAL layout), for
// the host to blend in linear space: colour premultiplied by opacity, no
// background. CPU twin: the frame itself (Image::pixels).
layout(local_size_x = 8, local_size_y = 8) in;

layout(std430, set = 0, binding = 0) readonly buffer Frame { vec4 pixels[]; };
layout(set = 0, binding = 1, rgba16f) uniform writeonly image2D target;

layout(push_constant) uniform Push {
    uint width;
    uint height;
} pc;

void main() {
    uvec2 p = gl_GlobalInvocationID.xy;
    if (p.x >= pc.width || p.y >= pc.height) return;
    imageStore(target, ivec2(p), pixels[p.y * pc.width + p.x]);
}
