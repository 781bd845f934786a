// All of tc's shared memory, in one place, sized from the slab shape
// (SLAB_EDGE, SLICES): the budget of the paper's section 7.3. `topocast
// occupancy` itemises it by reflecting these declarations from the SPIR-V
// (src/render/occupancy.rs: tc_shared_items), so this file is the one source of the
// budget for GLSL and Rust alike. Nothing here grows with the subgroup size:
// each subgroup keeps its node cache, its key stack and its particles in
// registers, and subgroups combine through a few shared atomics.
// Included by raycast/tc.comp after its specialization constants.
#ifndef TOPOCAST_TC_SHARED_GLSL
#define TOPOCAST_TC_SHARED_GLSL

// Slab cache (section 6): the weighted sums of eq. (1), numerator and
// denominator, of every sample of the slab (SLICES x RAYS each). Iso and
// mixed modes take the gradients of section 6 from the neighbouring rays'
// samples here.
shared float slab_num[SLICES * RAYS];
shared float slab_den[SLICES * RAYS];

// The packet's exchange in iso and mixed modes, whose rays advance in step
// (their gradients read each other's samples), triple-buffered by slab: each
// subgroup folds in whether all its rays are done, its loop cost and the
// sample it may skip to; slab i reads buffer i % 3 and clears (i + 2) % 3.
const uint X_STOP = 0u;     // 1 while every ray that writes a pixel is done (atomicAnd)
const uint X_COST = 1u;     // the subgroups' largest loop cost of the slab (atomicMax)
const uint X_SKIP = 2u;     // the sample every ray may skip to (atomicMin)
const uint X_WORDS = 4u;
shared uint exchange[3u * X_WORDS];
// Whether any subgroup of the packet stopped unfinished (its pass budget spent).
shared uint packet_unfinished;

#endif
