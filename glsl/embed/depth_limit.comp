#version 460
// Embedding: the host's depth image turned into each pixel's ray limit, the
// distance from the eye to the host's opaque surface through the pixel's
// centre (3e38, "none", where the depth is the host's far value). tc reads it
// (raycast/tc.comp, RayLimit) and takes no sample at or beyond it, so the
// volume ends at the host's geometry. The host's camera must be the
// renderer's (the same eye, view and field of view). CPU twin:
// src/embed.rs (embed::depth_limit).
#extension GL_EXT_samplerless_texture_functions : require
layout(local_size_x = 8, local_size_y = 8) in;

// Any depth format the host samples, depth aspect, one sample per pixel.
layout(set = 0, binding = 0) uniform texture2D host_depth;
layout(std430, set = 0, binding = 1) writeonly buffer RayLimit { float ray_limit[]; };

layout(push_constant) uniform Push {
    mat4 inverse_view_projection;   // the host's (projection * view)^-1, Vulkan clip space
    vec4 eye_far;                   // xyz the eye, w the depth of "nothing drawn" (1, or 0 reversed)
    uvec2 size;
} pc;

void main() {
    uvec2 p = gl_GlobalInvocationID.xy;
    if (p.x >= pc.size.x || p.y >= pc.size.y) return;
    float depth = texelFetch(host_depth, ivec2(p), 0).r;
    float limit = 3.0e38;   // no limit (not inf: drivers may assume finite floats)
    if (depth != pc.eye_far.w) {
        // Vulkan: NDC y = -1 is the top row, as topocast's pixel row 0.
        vec2 ndc = 2.0 * (vec2(p) + 0.5) / vec2(pc.size) - 1.0;
        vec4 world = pc.inverse_view_projection * vec4(ndc, depth, 1.0);
        // w = 0: a point at infinity (an infinite far plane): no limit.
        if (world.w != 0.0) limit = distance(world.xyz / world.w, pc.eye_far.xyz);
    }
    ray_limit[p.y * pc.size.x + p.x] = limit;
}
