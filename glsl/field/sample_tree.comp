#version 460
// `topocast sample --method tc`: eq. (1) at given points through the octree
// and its influence cache, at full detail (no LOD): descend to the deepest
// node holding the point, then gather the references of that node and of its
// ancestors (particles whose support exceeds a leaf live at coarser levels).
// Every loop is bounded by the depth or by a node's reference count.
#include "octree/common.glsl"
#include "shared/kernels.glsl"
layout(local_size_x = 64) in;

layout(std430, set = 0, binding = 0) readonly buffer ParamsBuf { OctreeParams params; };
layout(std430, set = 0, binding = 1) readonly buffer Nodes { OctreeNode nodes[]; };
layout(std430, set = 0, binding = 2) readonly buffer EntryValues { uint entry_values[]; };
layout(std430, set = 0, binding = 3) readonly buffer Particles { vec4 pos_h[]; };
layout(std430, set = 0, binding = 4) readonly buffer Values { float value[]; };
layout(std430, set = 0, binding = 5) readonly buffer Volumes { float volume[]; };
layout(std430, set = 0, binding = 6) readonly buffer Points { vec4 points[]; };
layout(std430, set = 0, binding = 7) writeonly buffer Samples { vec2 samples[]; };
layout(std430, set = 0, binding = 8) readonly buffer Counters { uint counters[]; };

layout(push_constant) uniform Push {
    uint point_count;
    uint kernel;
    uint interpolant;
} pc;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.point_count) return;
    OctreeParams t = params;
    vec3 x = points[i].xyz;
    uint node = 0u;
    for (uint level = 0u; level < 16u; ++level) {
        uint fc = nodes[node].first_child;
        if (fc == NONE) break;
        ivec3 c = node_coords(t, x, level + 1u) & 1;
        node = fc + uint(c.x * 4 + c.y * 2 + c.z);
    }
    float num = 0.0, den = 0.0;
    for (uint up = 0u; up < 16u && node != NONE; ++up) {
        OctreeNode n = nodes[node];
        for (uint e = n.own_start; e < n.own_start + n.own_count; ++e) {
            uint j = entry_values[e] & ~HOME_FLAG;
            vec4 p = pos_h[j];
            vec3 d = x - p.xyz;
            float d2 = dot(d, d);
            if (d2 < p.w * p.w) {
                float w = kernel_weight(pc.kernel, d2, p.w);
                num += (pc.interpolant == 1u ? volume[j] * value[j] : value[j]) * w;
                den += w;
            }
        }
        node = n.parent;
    }
    samples[i] = vec2(num, den);
}
