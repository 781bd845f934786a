// Position-based fluids (Macklin and Mueller 2013) with a carried
// concentration: what every pass of the solver shares. Every pass binds the
// same table (a pass that does not read a buffer has it removed by the
// compiler). CPU twin: src/sim/sph.rs (the functions named as each pass).
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#include "shared/types.glsl"
#include "shared/kernels.glsl"
#include "grid/cell.glsl"

layout(std430, set = 0, binding = 0) readonly buffer ParamsBuf { SphParams sph; };
layout(std430, set = 0, binding = 1) readonly buffer SolidsBuf { SphSolid solids[]; };
layout(std430, set = 0, binding = 2) readonly buffer ZonesBuf { SphZone zones[]; };
layout(std430, set = 0, binding = 3) buffer PosH { vec4 pos_h[]; };         // what the renderer reads: position, support h (h <= 0: empty slot)
layout(std430, set = 0, binding = 4) buffer Predicted { vec4 pred[]; };     // predicted position, h
layout(std430, set = 0, binding = 5) buffer Velocity { vec4 vel[]; };
layout(std430, set = 0, binding = 6) buffer LambdaDensity { vec2 lambda_density[]; };
layout(std430, set = 0, binding = 7) buffer Delta { vec4 delta[]; };        // position correction of one iteration
layout(std430, set = 0, binding = 8) buffer Value { float value[]; };       // concentration (the rendered field)
layout(std430, set = 0, binding = 9) buffer ValueRate { float value_rate[]; };
layout(std430, set = 0, binding = 10) buffer Volume { float volume[]; };    // m / rho, for the renderer
layout(std430, set = 0, binding = 11) buffer Mass { float mass[]; };
layout(std430, set = 0, binding = 12) buffer StatusBuf { SphStatus status; };
layout(std430, set = 0, binding = 13) readonly buffer GridBuf { GridParams grid; };
layout(std430, set = 0, binding = 14) readonly buffer CellStart { uint cell_start[]; };
layout(std430, set = 0, binding = 15) readonly buffer CellEnd { uint cell_end[]; };
layout(std430, set = 0, binding = 16) readonly buffer Order { uint order[]; };
layout(std430, set = 0, binding = 17) readonly buffer SpawnPosH { vec4 spawn_pos_h[]; };
layout(std430, set = 0, binding = 18) readonly buffer SpawnVelValue { vec4 spawn_vel_value[]; };
layout(std430, set = 0, binding = 19) readonly buffer SpawnMass { float spawn_mass[]; };
layout(std430, set = 0, binding = 20) buffer VelocityOut { vec4 vel_out[]; };
layout(std430, set = 0, binding = 21) buffer NeighbourList { uint neighbour_list[]; };   // counts.w entries per particle
layout(std430, set = 0, binding = 22) buffer NeighbourCount { uint neighbour_count[]; };
layout(std430, set = 0, binding = 23) buffer CompactOffset { uint compact_offset[]; };   // compaction: live flags, then their exclusive scan
layout(std430, set = 0, binding = 24) buffer CompactPosH { vec4 compact_pos_h[]; };
layout(std430, set = 0, binding = 25) buffer CompactVelocity { vec4 compact_vel[]; };
layout(std430, set = 0, binding = 26) buffer CompactValue { float compact_value[]; };
layout(std430, set = 0, binding = 27) buffer CompactMass { float compact_mass[]; };
layout(std430, set = 0, binding = 28) buffer CompactVolume { float compact_volume[]; };

layout(push_constant) uniform Push {
    uint slots;       // particle slots in use (live and empty)
    uint step;        // the step being taken (1-based)
    uint last;        // 1 on the last constraint iteration (the density check)
    uint spawn;       // emit.comp: particles to emit at slot `slots`
} pc;


// Wendland C2 with support h and its radial derivative dW/dr.
float sph_w(float r, float h) {
    float q = r / h;
    float t = max(1.0 - q, 0.0);
    float t2 = t * t;
    return 21.0 / (2.0 * PI * h * h * h) * t2 * t2 * (1.0 + 4.0 * q);
}
float sph_dw(float r, float h) {
    float q = r / h;
    float t = max(1.0 - q, 0.0);
    return -210.0 / (PI * h * h * h * h) * q * t * t * t;
}

// The kernel of a half-space wall at distance d: x, the share of the kernel
// inside it (3.5 U^6 - 4.5 U^7 + 1.5 U^8, U = 1 - d/h); y, the kernel's
// integral over the wall's plane, (21 / h)(U^5 - 1.5 U^6 + 4/7 U^7), which is
// minus the share's derivative along d. A particle inside (d < 0) counts as on it.
vec2 wall_kernel(float d, float h) {
    float u = clamp(1.0 - max(d, 0.0) / h, 0.0, 1.0);
    float u2 = u * u;
    float u5 = u2 * u2 * u;
    float u6 = u5 * u;
    return vec2(u6 * (3.5 - 4.5 * u + 1.5 * u2), 21.0 / h * (u5 - 1.5 * u6 + 4.0 / 7.0 * u6 * u));
}

// Signed distance from p to the box [lo, hi] (negative inside) and the
// outward normal of the nearest face or point.
float box_distance(vec3 lo, vec3 hi, vec3 p, out vec3 n) {
    vec3 v = min(p - lo, 0.0) + max(p - hi, 0.0);
    float len = length(v);
    if (len > 0.0) { n = v / len; return len; }
    vec3 a = p - lo;
    vec3 b = hi - p;
    float d = a.x; n = vec3(-1.0, 0.0, 0.0);
    if (b.x < d) { d = b.x; n = vec3(1.0, 0.0, 0.0); }
    if (a.y < d) { d = a.y; n = vec3(0.0, -1.0, 0.0); }
    if (b.y < d) { d = b.y; n = vec3(0.0, 1.0, 0.0); }
    if (a.z < d) { d = a.z; n = vec3(0.0, 0.0, -1.0); }
    if (b.z < d) { d = b.z; n = vec3(0.0, 0.0, 1.0); }
    return -d;
}
float rect_distance(vec2 lo, vec2 hi, vec2 p, out vec2 n) {
    vec2 v = min(p - lo, 0.0) + max(p - hi, 0.0);
    float len = length(v);
    if (len > 0.0) { n = v / len; return len; }
    vec2 a = p - lo;
    vec2 b = hi - p;
    float d = a.x; n = vec2(-1.0, 0.0);
    if (b.x < d) { d = b.x; n = vec2(1.0, 0.0); }
    if (a.y < d) { d = a.y; n = vec2(0.0, -1.0); }
    if (b.y < d) { d = b.y; n = vec2(0.0, 1.0); }
    return -d;
}

// Signed distance from p to a solid and the unit normal pointing out of it (into the fluid).
float solid_distance(SphSolid s, vec3 p, out vec3 n) {
    if (s.lo.w < 0.5) return box_distance(s.lo.xyz, s.hi.xyz, p, n);
    vec2 rel = p.xz - s.lo.xz;
    float rho = length(rel);
    vec2 radial = rho > 0.0 ? rel / rho : vec2(1.0, 0.0);
    vec2 n2;
    float d = rect_distance(vec2(s.hi.x, s.lo.y), vec2(s.hi.z, s.hi.y), vec2(rho, p.y), n2);
    n = vec3(n2.x * radial.x, n2.y, n2.x * radial.y);
    return d;
}

// Moves x out of every solid to the gap the solver keeps (solids in order).
vec3 keep_out_of_solids(vec3 x) {
    float gap = sph.limits.y;
    for (uint s = 0u; s < sph.counts.x; ++s) {
        vec3 n;
        float d = solid_distance(solids[s], x, n);
        if (d < gap) x += (gap - d) * n;
    }
    return x;
}

bool in_box(vec3 p, vec4 lo, vec4 hi) {
    return all(greaterThanEqual(p, lo.xyz)) && all(lessThanEqual(p, hi.xyz));
}

// The inflow zone holding p, or -1.
int inflow_zone(vec3 p) {
    for (uint z = 0u; z < sph.counts.y; ++z) {
        if (zones[z].lo.w < 0.5 && in_box(p, zones[z].lo, zones[z].hi)) return int(z);
    }
    return -1;
}

bool in_sink(vec3 p) {
    for (uint z = 0u; z < sph.counts.y; ++z) {
        if (zones[z].lo.w > 0.5 && in_box(p, zones[z].lo, zones[z].hi)) return true;
    }
    return false;
}

// The slots of the (up to) 27 grid cells around x, each slot once (a hashed
// table may map two cells to one slot); returns how many.
uint neighbour_slots(vec3 x, out uint slots[27]) {
    GridParams g = grid;
    ivec3 c = grid_cell_unclamped(x, g);
    uint n = 0u;
    for (int dz = -1; dz <= 1; ++dz)
    for (int dy = -1; dy <= 1; ++dy)
    for (int dx = -1; dx <= 1; ++dx) {
        ivec3 cc = c + ivec3(dx, dy, dz);
        if (!grid_cell_valid(cc, g)) continue;
        uint slot = grid_slot(cc, g);
        bool seen = false;
        if (g.flags.x == 0u) for (uint k = 0u; k < n; ++k) seen = seen || slots[k] == slot;
        if (!seen) { slots[n] = slot; ++n; }
    }
    return n;
}

// The loop over a particle's neighbour candidates: declares `j` (a particle
// index) for BODY; at most sph.counts.z candidates (a cut loop is counted).
#define FOR_EACH_CANDIDATE(X, BODY) { \
    uint nb_slots[27]; \
    uint nb_count = neighbour_slots(X, nb_slots); \
    uint nb_budget = sph.counts.z; \
    bool nb_cut = false; \
    for (uint nb_s = 0u; nb_s < nb_count; ++nb_s) { \
        uint nb_begin = cell_start[nb_slots[nb_s]]; \
        uint nb_end = min(cell_end[nb_slots[nb_s]], pc.slots); \
        if (nb_end > nb_begin + nb_budget) { nb_end = nb_begin + nb_budget; nb_cut = true; } \
        nb_budget -= nb_end > nb_begin ? nb_end - nb_begin : 0u; \
        for (uint nb_k = nb_begin; nb_k < nb_end; ++nb_k) { \
            uint j = order[nb_k]; \
            BODY \
        } \
    } \
    if (nb_cut) atomicAdd(status.removed.z, 1u); \
}

// A step's neighbours of i (within NEIGHBOUR_MARGIN x h_ij of its predicted
// position when the list was built, itself excluded): declares `j` for BODY.
#define FOR_EACH_NEIGHBOUR(I, BODY) { \
    uint nb_base = (I) * sph.counts.w; \
    uint nb_n = min(neighbour_count[I], sph.counts.w); \
    for (uint nb_k = 0u; nb_k < nb_n; ++nb_k) { \
        uint j = neighbour_list[nb_base + nb_k]; \
        BODY \
    } \
}

// Pairs farther apart than h_ij when the list is built may come within it
// while the constraint iterations move the particles.
const float NEIGHBOUR_MARGIN = 1.1;
