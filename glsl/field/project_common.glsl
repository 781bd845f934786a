// `topocast project` on the GPU: the pixels, the tiles and each particle's
// rectangle of tiles. The particles are uploaded flattened as
// (u, v, w, h): their coordinates on the image axes, their weight w_i and
// their support h.
// CPU twin: src/render/projection.rs (tile_rect, TileGrid).
#ifndef TOPOCAST_PROJECT_COMMON_GLSL
#define TOPOCAST_PROJECT_COMMON_GLSL

layout(push_constant) uniform Push {
    vec4 window;      // xmin, xmax, ymin, ymax on the image axes
    uint count;       // particles
    uint width;       // pixels
    uint height;
    uint tile;        // tile edge in pixels (a multiple of 8)
    uint tiles_x;
    uint tiles_y;
    uint intervals;   // the column table's steps in u = r^2 / h^2
    uint pass;        // the gather's pass (resumable)
    uint budget;      // loop iterations a pass may spend per SIMD batch
    uint pairs;       // (particle, tile) pairs in the sorted lists
} pc;

vec2 pixel_size() {
    return vec2((pc.window.y - pc.window.x) / float(pc.width), (pc.window.w - pc.window.z) / float(pc.height));
}

// The tiles whose pixels' centres may lie within a support of h at (u, v):
// the pixels' range widened by one on each side against rounding;
// x > z (empty) where the support misses the image or h <= 0.
ivec4 tile_rect(vec2 uv, float h) {
    vec2 d = pixel_size();
    vec2 lo = ceil((uv - h - pc.window.xz) / d - 0.5) - 1.0;
    vec2 hi = floor((uv + h - pc.window.xz) / d - 0.5) + 1.0;
    vec2 top = vec2(float(pc.width) - 1.0, float(pc.height) - 1.0);
    if (!(h > 0.0) || any(greaterThan(lo, top)) || any(lessThan(hi, vec2(0.0)))) return ivec4(1, 1, 0, 0);
    ivec2 a = ivec2(clamp(lo, vec2(0.0), top)) / int(pc.tile);
    ivec2 b = ivec2(clamp(hi, vec2(0.0), top)) / int(pc.tile);
    return ivec4(a, b);
}

#endif
