#version 460
// LSD radix sort, pass 3 of 3 per digit: each workgroup moves its tile's keys
// and values to their stable positions: the scanned histogram gives the
// (digit, tile) offset and a workgroup prefix sum of per-digit flags gives each
// key's rank among equal digits of the tile. Sixteen 16-bit counters are packed
// into two uvec4 so that one subgroup scan serves eight digits.
// CPU twin: src/sort.rs (radix_sort_cpu).
#include "shared/subgroup_scan.glsl"
#include "shared/types.glsl"

layout(local_size_x = 256) in;
const uint TILE = 1024u;
const uint CHUNK = 256u;
const uint RADIX = 16u;

layout(std430, set = 0, binding = 0) readonly buffer KeysIn { uint keys_in[]; };
layout(std430, set = 0, binding = 1) readonly buffer ValuesIn { uint values_in[]; };
layout(std430, set = 0, binding = 2) writeonly buffer KeysOut { uint keys_out[]; };
layout(std430, set = 0, binding = 3) writeonly buffer ValuesOut { uint values_out[]; };
layout(std430, set = 0, binding = 4) readonly buffer Offsets { uint offsets[]; };
layout(std430, set = 0, binding = 5) readonly buffer Control { SortControl control; };

layout(push_constant) uniform Push {
    uint shift;
} pc;

shared uint s_base[RADIX];

uint packed_counter(uvec4 lo, uvec4 hi, uint digit) {
    uvec4 v = digit < 8u ? lo : hi;
    uint d = digit & 7u;
    uint word = v[d >> 1u];
    return (word >> ((d & 1u) * 16u)) & 0xFFFFu;
}

void main() {
    uint count = control.count.x;
    uint tile_count = control.count.y;
    uint tile = gl_WorkGroupID.x;
    if (gl_LocalInvocationIndex < RADIX)
        s_base[gl_LocalInvocationIndex] = offsets[gl_LocalInvocationIndex * tile_count + tile];
    barrier();
    uint rank = scan_rank();
    for (uint chunk = 0u; chunk < TILE / CHUNK; ++chunk) {
        uint i = tile * TILE + chunk * CHUNK + rank;
        bool valid = i < count;
        uint key = valid ? keys_in[i] : 0u;
        uint value = valid ? values_in[i] : 0u;
        uint digit = (key >> pc.shift) & (RADIX - 1u);
        uvec4 flag_lo = uvec4(0u);
        uvec4 flag_hi = uvec4(0u);
        if (valid) {
            uint d = digit & 7u;
            uvec4 one = uvec4(0u);
            one[d >> 1u] = 1u << ((d & 1u) * 16u);
            if (digit < 8u) flag_lo = one; else flag_hi = one;
        }
        uvec4 total_lo, total_hi;
        uvec4 prefix_lo = workgroup_exclusive_add(flag_lo, total_lo);
        uvec4 prefix_hi = workgroup_exclusive_add(flag_hi, total_hi);
        if (valid) {
            uint dst = s_base[digit] + packed_counter(prefix_lo, prefix_hi, digit);
            keys_out[dst] = key;
            values_out[dst] = value;
        }
        barrier();
        if (gl_LocalInvocationIndex < RADIX)
            s_base[gl_LocalInvocationIndex] += packed_counter(total_lo, total_hi, gl_LocalInvocationIndex);
        barrier();
    }
}
