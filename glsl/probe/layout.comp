#version 460
// Not run: it exists so that build.rs reflects the layout of every shared
// struct, which tests/layout.rs compares with the Rust twins.
#include "shared/types.glsl"
layout(local_size_x = 1) in;
layout(std430, set = 0, binding = 0) buffer A { Bounds bounds[]; };
layout(std430, set = 0, binding = 1) buffer B { GridParams grids[]; };
layout(std430, set = 0, binding = 2) buffer C { RenderParams params[]; };
layout(std430, set = 0, binding = 3) buffer D { Flags flags[]; };
layout(std430, set = 0, binding = 4) buffer E { OctreeParams octree_params[]; };
layout(std430, set = 0, binding = 5) buffer F { OctreeNode octree_nodes[]; };
layout(std430, set = 0, binding = 6) buffer G { TcParams tc_params[]; };
layout(std430, set = 0, binding = 7) buffer H { SphParams sph_params[]; };
layout(std430, set = 0, binding = 8) buffer I { SphSolid sph_solids[]; };
layout(std430, set = 0, binding = 9) buffer J { SphZone sph_zones[]; };
layout(std430, set = 0, binding = 10) buffer K { SphStatus sph_status[]; };
layout(std430, set = 0, binding = 11) buffer L { BasicRay basic_rays[]; };
void main() {
    bounds[0].count.x = grids[0].flags.x + params[0].image.x + flags[0].gather_exceeded
        + octree_params[0].depth.x + octree_nodes[0].lod_count + tc_params[0].mode.x
        + sph_params[0].counts.x + uint(sph_solids[0].lo.w + sph_zones[0].velocity.w) + sph_status[0].bad.x + basic_rays[0].at.x;
}
