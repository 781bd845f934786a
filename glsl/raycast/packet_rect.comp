#version 460
// The packets tc's first pass runs: those holding a pixel whose ray may meet
// the particles' bounds (the box every ray of raycast/tc.comp is clipped to).
// Where all 8 corners of the box lie in front of the eye, the box projects
// inside their projections' rectangle, and so does every pixel centre whose
// ray meets it; otherwise (the eye in or beside the box) every packet. A far
// camera's frame then launches a few packets instead of all (each launch
// costs its setup even where all its rays miss). CPU twin: render::tc::packet_rect.
#extension GL_GOOGLE_include_directive : require
#include "shared/types.glsl"

layout(local_size_x = 1) in;

layout(std430, set = 0, binding = 0) readonly buffer RenderBuf { RenderParams params; };
layout(std430, set = 0, binding = 1) readonly buffer BoundsBuf { Bounds bounds; };
layout(std430, set = 0, binding = 2) writeonly buffer Unfinished { uvec4 unfinished[]; };

layout(push_constant) uniform Push {
    uint entry;       // the entry of `unfinished` to write: (packets x, y, 1, x0 | y0 << 16)
    uint packets_x;   // packets per image row and column
    uint packets_y;
    uint stride;      // pixels between packets
} pc;

void main() {
    RenderParams p = params;
    Bounds b = bounds;
    uvec4 all_packets = uvec4(pc.packets_x, pc.packets_y, 1u, 0u);
    if (b.count.x == 0u) { unfinished[pc.entry] = uvec4(0u, 0u, 1u, 0u); return; }
    vec2 lo = vec2(1.0e30), hi = vec2(-1.0e30);
    bool in_front = true;
    for (uint c = 0u; c < 8u; ++c) {
        vec3 x = vec3((c & 1u) != 0u ? b.hi.x : b.lo.x, (c & 2u) != 0u ? b.hi.y : b.lo.y, (c & 4u) != 0u ? b.hi.z : b.lo.z);
        vec3 d = x - p.eye.xyz;
        float z = dot(d, p.forward.xyz);
        // (An orthographic camera sees every point, its rays parallel.)
        bool ortho = p.limits.w != 0u;
        in_front = in_front && (ortho || z > 1.0e-6 * length(d));
        // The pixel whose centre's ray points at x (camera_ray inverted).
        vec2 s = vec2(dot(d, p.right.xyz), dot(d, p.up.xyz)) / (ortho ? 1.0 : max(z, 1.0e-30));
        vec2 px = vec2((s.x / (p.eye.w * p.right.w) + 1.0) * 0.5 * float(p.image.x),
                       (1.0 - s.y / p.eye.w) * 0.5 * float(p.image.y)) - 0.5;
        lo = min(lo, px); hi = max(hi, px);
    }
    if (!in_front) { unfinished[pc.entry] = all_packets; return; }
    // Pixels x0..x1, y0..y1 (a pixel of margin for rounding), then their packets.
    vec2 size = vec2(p.image.xy);
    if (hi.x < -2.0 || hi.y < -2.0 || lo.x > size.x + 1.0 || lo.y > size.y + 1.0) {
        unfinished[pc.entry] = uvec4(0u, 0u, 1u, 0u);
        return;
    }
    uvec2 p0 = uvec2(clamp(floor(lo) - 1.0, vec2(0.0), size - 1.0));
    uvec2 p1 = uvec2(clamp(ceil(hi) + 1.0, vec2(0.0), size - 1.0));
    uvec2 k0 = p0 / pc.stride, k1 = min(p1 / pc.stride, uvec2(pc.packets_x, pc.packets_y) - 1u);
    unfinished[pc.entry] = uvec4(k1 - k0 + 1u, 1u, k0.x | k0.y << 16u);
}
