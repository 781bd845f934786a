#version 460
// Sizes the basic raycaster's uniform grid from the reduced bounds: cell edge at
// least the largest support radius (so a sample's neighbours lie in its 27
// cells) and at least 1/1024 of the extent; dense addressing when the cells fit
// the table, hashed otherwise. CPU twin: src/render/grid.rs (grid_setup).
#include "shared/types.glsl"

layout(local_size_x = 1) in;

layout(std430, set = 0, binding = 0) readonly buffer BoundsBuf { Bounds bounds; };
layout(std430, set = 0, binding = 1) writeonly buffer GridBuf { GridParams grid; };

layout(push_constant) uniform Push {
    uint table_size;   // a power of two
} pc;

void main() {
    Bounds b = bounds;
    vec3 extent = max(b.hi.xyz - b.lo.xyz, vec3(0.0));
    float max_extent = max(extent.x, max(extent.y, extent.z));
    float cell = max(b.lo.w, max_extent / 1024.0);
    if (!(cell > 0.0) || b.count.x == 0u) cell = 1.0;
    uvec3 dims = uvec3(clamp(ceil(extent / cell), vec3(1.0), vec3(1024.0)));
    uint cells = dims.x * dims.y * dims.z;
    grid.origin_cell = vec4(b.lo.xyz, cell);
    grid.dims_mask = uvec4(dims, pc.table_size - 1u);
    grid.flags = uvec4(cells <= pc.table_size ? 1u : 0u, cells, 0u, 0u);
}
