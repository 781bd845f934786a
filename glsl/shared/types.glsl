// Structs shared between GLSL and Rust. Each one has a #[repr(C)] twin in
// src/gpu_types.rs; tests/layout.rs checks that sizes and offsets agree with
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
    vec4 eye;           // xyz: camera position, w: tan(vertical fov / 2)
    vec4 right;         // xyz: unit right vector, w: aspect (width / height)
    vec4 up;            // xyz: unit up vector, w: step along the ray
    vec4 forward;       // xyz: unit view direction, w: opacity exponent (step / reference step)
    vec4 tf_domain;     // x: value at the first table entry, y: 1 / (last - first), z: early-termination alpha, w: weight sum where the edge fade ends (0: hard edge)
    uvec4 image;        // x: width, y: height, z: kernel (0 Wendland C2, 1 cubic spline), w: interpolant (0 Shepard, 1 SPH)
    uvec4 limits;       // x: max samples per ray, y: transfer-function entries, zw: unused
};

// Counters a kernel raises when a bounded loop hit its bound.
struct Flags {
    uint ray_steps_exceeded;
    uint gather_exceeded;
    uint reserved0;
    uint reserved1;
};

#endif
