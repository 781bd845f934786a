// Work counters of a raycast (Flags.work_lo / work_hi, summed over a frame as
// 64-bit counts): what the work of a lavapipe run says of any GPU. Each lane
// counts in registers; one add per subgroup and counter at the end of a pass.
// The including shader declares `flags` (a Flags block). CPU side:
// src/render/mod.rs (WorkCounter, Work).
#ifndef TOPOCAST_WORK_GLSL
#define TOPOCAST_WORK_GLSL
#extension GL_KHR_shader_subgroup_arithmetic : require

const uint WORK_CANDIDATE_TESTS = 0u;     // (sample, particle) distance tests
const uint WORK_USEFUL_PAIRS = 1u;        // ... of them inside the particle's support
const uint WORK_KERNEL_EVALUATIONS = 2u;  // kernel evaluations executed (every lane's samples of each slice its subgroup runs)
const uint WORK_BARRIERS = 3u;            // workgroup barriers executed, per workgroup
const uint WORK_REFERENCES_READ = 4u;     // list entries read (influence references, grid cells' particles)
const uint WORK_SAMPLES = 5u;             // ray samples evaluated
const uint WORK_NODE_CACHE_FILLS = 6u;    // tc: node-cache fills (walks, corners, ancestors)
const uint WORK_COARSE_SAMPLES = 7u;      // tc: samples at a level coarser than the leaves (LOD) or in a slab 2 or 4 steps apart
const uint WORK_COUNTERS = 8u;

// A 64-bit add as two 32-bit atomics: the low word's old value says whether it wrapped.
void work_add(uint which, uint v) {
    if (v == 0u) return;
    uint old = atomicAdd(flags.work_lo[which], v);
    if (old + v < old) atomicAdd(flags.work_hi[which], 1u);
}

// Adds every lane's count (subgroup-uniform control flow).
void work_add_subgroup(uint which, uint v) {
    uint total = subgroupAdd(v);
    if (subgroupElect()) work_add(which, total);
}

#endif
