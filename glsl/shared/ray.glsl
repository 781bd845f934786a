// One rendering model for every method: camera rays, the fixed sample lattice
// t = k * step along each ray, transfer-function lookup and front-to-back
// compositing with opacity corrected for the step. CPU twin: src/render/model.rs.
// The including shader declares `tf_table`, a samplerBuffer of RGBA entries.
#ifndef TOPOCAST_RAY_GLSL
#define TOPOCAST_RAY_GLSL
#include "types.glsl"

// Pixel centre's offsets along right and up on the image plane: at unit
// distance, or (orthographic, limits.w 1) in world units.
vec2 camera_screen(RenderParams p, uvec2 pixel) {
    float sx = (2.0 * (float(pixel.x) + 0.5) / float(p.image.x) - 1.0) * p.eye.w * p.right.w;
    float sy = (1.0 - 2.0 * (float(pixel.y) + 0.5) / float(p.image.y)) * p.eye.w;
    return vec2(sx, sy);
}

bool camera_ortho(RenderParams p) { return p.limits.w != 0u; }

vec3 camera_ray(RenderParams p, uvec2 pixel) {
    if (camera_ortho(p)) return p.forward.xyz;
    vec2 s = camera_screen(p, pixel);
    return normalize(p.forward.xyz + s.x * p.right.xyz + s.y * p.up.xyz);
}

// Where the pixel's ray starts (t = 0): the eye, or its point of the plane
// through the eye normal to the view (orthographic).
vec3 camera_origin(RenderParams p, uvec2 pixel) {
    if (!camera_ortho(p)) return p.eye.xyz;
    vec2 s = camera_screen(p, pixel);
    return p.eye.xyz + s.x * p.right.xyz + s.y * p.up.xyz;
}

// Entry and exit distance of a ray through the box [lo, hi]; false if it misses.
bool ray_box(vec3 origin, vec3 dir, vec3 lo, vec3 hi, out float t_enter, out float t_exit) {
    vec3 inv = 1.0 / dir;   // IEEE: +-inf for a zero component, which the min/max below handle
    vec3 t0 = (lo - origin) * inv;
    vec3 t1 = (hi - origin) * inv;
    vec3 tmin = min(t0, t1);
    vec3 tmax = max(t0, t1);
    t_enter = max(max(tmin.x, tmin.y), max(tmin.z, 0.0));
    t_exit = min(tmax.x, min(tmax.y, tmax.z));
    return t_exit >= t_enter && !(lo.x > hi.x);
}

vec4 transfer_lookup(RenderParams p, float value) {
    uint n = p.limits.y;
    float u = clamp((value - p.tf_domain.x) * p.tf_domain.y, 0.0, 1.0) * float(n - 1u);
    uint i = min(uint(u), n - 2u);
    return mix(texelFetch(tf_table, int(i)), texelFetch(tf_table, int(i + 1u)), u - float(i));
}

// Opacity falls smoothly to zero where the kernel weights thin out (the free
// surface), so the field's edge is continuous instead of a hard shell;
// tf_domain.w is the weight sum at which the fade ends (0: hard edge).
float edge_fade(RenderParams p, float weight_sum) {
    return p.tf_domain.w > 0.0 ? smoothstep(0.0, 1.0, weight_sum / p.tf_domain.w) : 1.0;
}

// Front-to-back "over": colour is premultiplied, alpha corrected for the
// step; `spacing`: the sample stands for that many steps (tc's adaptive
// sample spacing).
// MIP (limits.z 1) keeps the largest covered value in acc.x and 1 in acc.y
// once covered; the host maps it through the transfer function
// (Shading::mip_colour), and alpha stays 0, so no ray terminates early.
// Early ray termination without a jump (twin: Shading::approach_opaque).
// Past s = 2 ert - 1 (tf_domain.z is ert) the opacity climbs twice as fast
// and is exactly 1 once it would pass ert, so the stop there (ray_opaque)
// leaves out nothing: every later sample would weigh 1 - 1 = 0. A plain
// threshold makes the image jump by a whole sample wherever rounding puts
// the opacity on either side of it (a sum in another order: another
// tree, another rank, f64 against f32).
float approach_opaque(RenderParams p, float a) {
    return min(1.0, max(a, 2.0 * a - (2.0 * p.tf_domain.z - 1.0)));
}

bool ray_opaque(vec4 acc) {
    return acc.a >= 1.0;
}

void composite_spaced(RenderParams p, float value, float weight_sum, float spacing, inout vec4 acc) {
    if (p.limits.z == 1u) {
        acc.x = acc.y > 0.0 ? max(acc.x, value) : value;
        acc.y = 1.0;
        return;
    }
    vec4 c = transfer_lookup(p, value);
    float alpha = (1.0 - pow(1.0 - c.a, p.forward.w * spacing)) * edge_fade(p, weight_sum);
    float w = (1.0 - acc.a) * alpha;
    acc.rgb += w * c.rgb;
    acc.a = approach_opaque(p, acc.a + w);
}

void composite(RenderParams p, float value, float weight_sum, inout vec4 acc) {
    composite_spaced(p, value, weight_sum, 1.0, acc);
}

// Isosurface shading with a headlight (CPU twin: src/render/model.rs): only
// the share of the gradient along the view matters.
const float ISO_AMBIENT = 0.3;
const float ISO_SPECULAR = 0.25;
const float ISO_SHININESS = 32.0;

// |g_view| / |g| of an eye-space gradient (1 where it vanishes).
float view_alignment(vec3 g) {
    float n = length(g);
    return n > 0.0 ? min(abs(g.z) / n, 1.0) : 1.0;
}

// Front-to-back "over" of an isosurface crossing with colour tf(iso).
void composite_surface(RenderParams p, float iso, float alignment, float opacity, inout vec4 acc) {
    vec4 c = transfer_lookup(p, iso);
    float light = ISO_AMBIENT + (1.0 - ISO_AMBIENT) * alignment;
    float spec = ISO_SPECULAR * pow(alignment, ISO_SHININESS);
    float w = (1.0 - acc.a) * opacity;
    acc.rgb += w * (c.rgb * light + spec);
    acc.a = approach_opaque(p, acc.a + w);
}

// lavapipe (llvmpipe) ends every loop of a shader once their iterations
// together reach 65535 per SIMD batch, silently, and from then on every loop
// runs its body once and stops. A loop of `n` (>= 2, not a constant, so it
// is not unrolled) iterations run after the real work therefore counts fewer
// than n exactly when the limiter fired: the canary that turns lavapipe's
// silent cut into a flag the host reports (on other drivers it always counts n).
bool loop_limiter_fired(uint n) {
    uint counted = 0u;
    for (uint i = 0u; i < n; ++i) counted += 1u;
    return counted != n;
}

#endif
