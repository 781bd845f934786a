#version 460
// Embedding: a frame's linear premultiplied RGBA (the raycasters' output
// buffer) composited over the background and encoded as sRGB into the host's
// storage image (rgba8, GENERAL layout). CPU twin: src/render/mod.rs
// (Image::to_rgba8), whose PNG this matches to within rounding.
layout(local_size_x = 8, local_size_y = 8) in;

layout(std430, set = 0, binding = 0) readonly buffer Frame { vec4 pixels[]; };
layout(set = 0, binding = 1, rgba8) uniform writeonly image2D target;

layout(push_constant) uniform Push {
    uint width;
    uint height;
} pc;

// src/render/mod.rs BACKGROUND.
const vec3 BACKGROUND = vec3(0.02, 0.02, 0.03);

float linear_to_srgb(float c) {
    c = clamp(c, 0.0, 1.0);
    return c <= 0.0031308 ? 12.92 * c : 1.055 * pow(c, 1.0 / 2.4) - 0.055;
}

void main() {
    uvec2 p = gl_GlobalInvocationID.xy;
    if (p.x >= pc.width || p.y >= pc.height) return;
    vec4 c = pixels[p.y * pc.width + p.x];
    vec3 rgb = c.rgb + (1.0 - c.a) * BACKGROUND;
    imageStore(target, ivec2(p), vec4(linear_to_srgb(rgb.r), linear_to_srgb(rgb.g), linear_to_srgb(rgb.b), 1.0));
}
