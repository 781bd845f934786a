// Structs shared between GLSL and Rust. Each one has a #[repr(C)] twin in
// src/gpu/types.rs; tests/layout.rs checks that sizes and offsets agree with
// what glslang laid out (reflected from glsl/probe/layout.comp).
#ifndef TOPOCAST_TYPES_GLSL
#define TOPOCAST_TYPES_GLSL

// Bounds of the particles' supports, written by bounds/finish.comp.
struct Bounds {
    vec4 lo;        // xyz: min over particles of p - h; w: largest support radius h
    vec4 hi;        // xyz: max over particles of p + h; w: smallest support radius h
    uvec4 count;    // x: particles that entered the reduction; yzw: unused
};

// The uniform grid of the basic raycaster, written by grid/setup.comp.
struct GridParams {
    vec4 origin_cell;   // xyz: grid origin (= Bounds.lo), w: cell edge (>= largest h)
    uvec4 dims_mask;    // xyz: cells per axis, w: hash table size - 1 (a power of two minus one)
    uvec4 flags;        // x: 1 if the grid is dense (cell index == slot), 0 if hashed
};

// Camera, transfer-function domain and sampling of one raycast.
struct RenderParams {
    vec4 eye;           // xyz: camera position, w: tan(vertical fov / 2), or the half height (orthographic)
    vec4 right;         // xyz: unit right vector, w: aspect (width / height)
    vec4 up;            // xyz: unit up vector, w: step along the ray
    vec4 forward;       // xyz: unit view direction, w: opacity exponent (step / reference step)
    vec4 tf_domain;     // x: value at the first table entry, y: 1 / (last - first), z: early-termination alpha, w: weight sum where the edge fade ends (0: hard edge)
    uvec4 image;        // x: width, y: height, z: kernel (0 Wendland C2, 1 cubic spline), w: interpolant (0 Shepard, 1 SPH)
    uvec4 limits;       // x: max samples per ray, y: transfer-function entries, z: 1 for MIP (compositing keeps the maximum), w: 1 for an orthographic camera (eye.w is then the image's half height in world units)
};

// Counters a kernel raises when a bounded loop hit its bound or a fallback
// path was taken; the host reports them under `fallbacks`.
struct Flags {
    uint ray_steps_exceeded;   // rays cut at limits.x samples
    uint gather_exceeded;      // slabs whose nodes did not fit the node cache (gathered per sample instead)
    uint walk_exceeded;        // tree walks that hit their step bound (restarted from the root)
    uint slab_loop_exceeded;   // rays or slabs whose loops ran past what lavapipe allows one dispatch (65535)
    uint lod_slabs;            // tc: slabs rendered from LOD particles (a coarser level than the leaves)
    uint spaced_slabs;         // tc: slabs sampled more than one step apart (adaptive spacing)
    // Work done, summed over the frame as 64-bit counts (low and high words;
    // indices WORK_* in shared/work.glsl): what a lavapipe run says of a GPU.
    uint work_lo[8];
    uint work_hi[8];
};

// Where one ray of the basic raycaster resumes (glsl/raycast/basic.comp): a
// pass that spends its loop budget pauses the ray here, mid-sample if need be.
struct BasicRay {
    uvec4 at;      // x: next sample k, y: next of its 27 cells, z: next particle in that cell (NONE: from the start), w: 1 while unfinished
    vec4 sums;     // xy: the paused sample's numerator and denominator of eq. (1)
};

// Control block of one exclusive scan (scan/setup.comp writes it): the count
// of each level and the indirect dispatch arguments of its two passes.
const uint SCAN_MAX_LEVELS = 4u;
struct ScanLevel {
    uvec4 count;        // x: elements at this level
    uvec4 scan_groups;  // xyz: VkDispatchIndirectCommand of scan/scan_blocks.comp
    uvec4 add_groups;   // xyz: VkDispatchIndirectCommand of scan/add_block_offsets.comp
};
struct ScanControl {
    uvec4 total;        // x: sum of all elements (written by the single-block level)
    ScanLevel levels[SCAN_MAX_LEVELS];
};

// Control block of one radix sort (sort/setup.comp writes it).
struct SortControl {
    uvec4 count;        // x: pairs to sort, y: tiles, z: histogram entries (RADIX per tile)
    uvec4 groups;       // xyz: VkDispatchIndirectCommand of histogram and scatter
};

// The octree's frame (octree/setup.comp writes it).
struct OctreeParams {
    vec4 origin_edge;   // xyz: origin of the root cube (the supports' min corner), w: root edge L
    vec4 inv_edge;      // x: 1 / L; yzw: unused
    uvec4 depth;        // x: leaf depth D, y: maximum depth, z: particle count, w: unused
};

// One node of Zhou's node array. Children of a node are 8 consecutive nodes.
struct OctreeNode {
    uint key;           // level-prefixed shuffled xyz key: (1 << 3 level) | x1y1z1 ... xlylzl
    uint parent;        // node index; NONE for the root
    uint first_child;   // node index of child 0; NONE for a leaf
    uint level;
    uint own_start;     // influence cache: entries of original particles whose home level is this level
    uint own_count;
    uint lod_start;     // influence cache of the level-of-detail particles of this level
    uint lod_count;
};

// Switches and settings of the topology-cached raycaster (raycast/tc.comp).
struct TcParams {
    uvec4 switches;     // x: node cache, y: influence cache, z: slab cache, w: LOD (1 on, 0 off); a record only: tc.comp takes them as specialization constants
    uvec4 mode;         // x: 0 dvr, 1 iso, 2 mixed; y: packet stride in pixels; z: leaf depth override (unused); w: the most one step adds to a ray (adaptive spacing), float bits
    vec4 lod;           // x: LOD bias (levels; > 0 coarser), y: iso value, z: iso opacity in mixed mode, w: pixel size at unit distance
    vec4 tolerance;     // x: widest value range a LOD particle may stand for, y: least fill of its node (the error tolerance); z: 1 where a tolerance is set (0: the footprint rule alone); w: the error budget of adaptive spacing per ray (0: every step sampled)
    vec4 segment_lo;    // sort-last ranks (src/render/tc.rs Segment): xyz the half-open box's low corner, w 1 to cast only samples inside it (0: whole rays)
    vec4 segment_hi;    // xyz its high corner (exclusive); w 1 where pass 0 starts each ray from the opacity in the image (the domains in front)
};

// The SPH solver (src/sim/sph.rs, glsl/sph/*.comp): constants of one run.
struct SphParams {
    vec4 gravity_dt;    // xyz: gravity (m/s^2), w: time step (s)
    vec4 fluid;         // x: rest density, y: constraint relaxation (added to the gradients' squared sum), z: XSPH viscosity, w: diffusion coefficient of the concentration (m^2/s)
    vec4 limits;        // x: farthest a particle may move in one step (the velocity check), y: gap kept from every solid, z: tensile correction strength (scaled to lambda's units), w: constraint iterations per step
    uvec4 counts;       // x: solids, y: zones, z: neighbour candidates one particle may visit, w: neighbour-list entries per particle
    vec4 domain_lo;     // xyz: the domain's min corner; a particle outside the domain is lost (removed and counted)
    vec4 domain_hi;     // xyz: its max corner
};

// A solid the fluid is kept out of: lo.w = 0: the box [lo, hi]; lo.w = 1: the
// ring of radii [hi.x, hi.z] around the vertical axis through (lo.x, lo.z),
// for heights [lo.y, hi.y].
struct SphSolid {
    vec4 lo;
    vec4 hi;
};

// A box region: lo.w = 0: inflow (particles in it move at velocity.xyz and,
// when velocity.w >= 0, carry concentration velocity.w); lo.w = 1: sink
// (particles in it are removed).
struct SphZone {
    vec4 lo;
    vec4 hi;
    vec4 velocity;
};

// What the solver reports back (a few bytes, read once per frame).
struct SphStatus {
    uvec4 bad;          // x: first step with a non-finite value or a too-fast particle (0xffffffff: none), y: reasons seen (1 non-finite, 2 too fast), zw: unused
    uvec4 removed;      // x: lost (left the domain), y: taken by sinks, z: neighbour searches cut (candidates over budget or a full list), w: sum over particles of round(1e5 x compression) after the last iteration of the latest step
    uvec4 maxima;       // float bits since the last reset: x: largest speed, y: largest compression rho / rho0 - 1 after the last iteration, zw: unused
};

#endif
