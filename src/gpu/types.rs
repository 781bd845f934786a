//! `#[repr(C)]` twins of the structs in `glsl/shared/types.glsl`.
//! `tests/layout.rs` checks sizes and offsets against the reflected SPIR-V.

use bytemuck::{Pod, Zeroable};

/// Bounds of the particles' supports, written by `bounds/finish.comp`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct Bounds {
    /// xyz: min of p - h; w: largest h.
    pub lo: [f32; 4],
    /// xyz: max of p + h; w: smallest h.
    pub hi: [f32; 4],
    /// x: particles that entered the reduction; yzw: unused.
    pub count: [u32; 4],
}

/// The uniform grid of the basic raycaster, written by `grid/setup.comp`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct GridParams {
    /// xyz: grid origin (= [`Bounds::lo`]), w: cell edge (at least the largest h).
    pub origin_cell: [f32; 4],
    /// xyz: cells per axis, w: hash table size - 1 (a power of two minus one).
    pub dims_mask: [u32; 4],
    /// x: 1 if the grid is dense (cell index == slot), 0 if hashed.
    pub flags: [u32; 4],
}

/// Camera, transfer-function domain and sampling of one raycast (every GPU
/// method reads it).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct RenderParams {
    /// xyz: camera position, w: tan(vertical fov / 2).
    pub eye: [f32; 4],
    /// xyz: unit right vector, w: aspect (width / height).
    pub right: [f32; 4],
    /// xyz: unit up vector, w: step along the ray.
    pub up: [f32; 4],
    /// xyz: unit view direction, w: opacity exponent (step / reference step).
    pub forward: [f32; 4],
    /// x: value at the first table entry, y: 1 / (last - first), z: early-termination
    /// alpha, w: weight sum where the edge fade ends (0: hard edge).
    pub tf_domain: [f32; 4],
    /// x: width, y: height (pixels), z: kernel (0 Wendland C2, 1 cubic spline),
    /// w: interpolant (0 Shepard, 1 SPH).
    pub image: [u32; 4],
    /// x: max samples per ray, y: transfer-function entries; zw: unused.
    pub limits: [u32; 4],
}

/// Where a ray of the basic raycaster resumes between passes (GPU only; the
/// host sizes and clears the buffer).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct BasicRay {
    /// x: next sample k, y: next of its 27 cells, z: next particle in that cell
    /// (`NONE`: from the start), w: 1 while unfinished.
    pub at: [u32; 4],
    /// xy: the paused sample's numerator and denominator of eq. (1).
    pub sums: [f32; 4],
}

/// Counters a kernel raises when a bounded loop hit its bound or a fallback
/// path was taken; the host reports them under `fallbacks`
/// ([`crate::render::flag_fallbacks`]).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq, Eq)]
pub struct Flags {
    /// Rays cut at the sample bound (x of [`RenderParams::limits`]).
    pub ray_steps_exceeded: u32,
    /// Slabs whose nodes did not fit the node cache (gathered per sample instead).
    pub gather_exceeded: u32,
    /// Tree walks that hit their step bound (restarted from the root).
    pub walk_exceeded: u32,
    /// Rays or slabs whose loops ran past what lavapipe allows one dispatch (65535).
    pub slab_loop_exceeded: u32,
    /// tc: slabs rendered from LOD particles (a coarser level than the leaves).
    pub lod_slabs: u32,
    /// tc: slabs sampled more than one step apart (adaptive spacing).
    pub spaced_slabs: u32,
    /// Work counters (low words), indexed by [`crate::render::WorkCounter`].
    pub work_lo: [u32; 8],
    /// Their high words: each counter is `work_hi << 32 | work_lo`, summed over the frame.
    pub work_hi: [u32; 8],
}

/// Switches and settings of the topology-cached raycaster (`raycast/tc.comp`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct TcParams {
    /// x: node cache, y: influence cache, z: slab cache, w: LOD (1 on, 0 off); a
    /// record only: the raycast takes the switches as specialization constants.
    pub switches: [u32; 4],
    /// x: 0 dvr, 1 iso, 2 mixed; y: packet stride in pixels; z: leaf depth override
    /// (unused); w: the most one step adds to a ray's colour or opacity (f32
    /// bits; adaptive spacing's prior for a ray about to meet a surface).
    pub mode: [u32; 4],
    /// x: LOD bias in levels (> 0 coarser), y: iso value, z: iso opacity (mixed),
    /// w: pixel size at unit distance.
    pub lod: [f32; 4],
    /// x: the widest range of original values a LOD particle may stand for,
    /// y: the least fill of its node (from the error tolerance); z: 1 where a
    /// tolerance is set (0: the footprint rule alone); w: the error budget of
    /// adaptive spacing per ray (0: every step sampled).
    pub tolerance: [f32; 4],
    /// Sort-last ranks ([`crate::render::tc::Segment`]): xyz the half-open
    /// box's low corner, w 1 to cast only the samples inside it.
    pub segment_lo: [f32; 4],
    /// xyz the box's high corner (exclusive); w 1 where pass 0 starts each
    /// ray from the opacity the image holds (the domains in front).
    pub segment_hi: [f32; 4],
}

/// The octree's frame, written by `octree/setup.comp`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct OctreeParams {
    /// xyz: root cube origin (the supports' min corner), w: root edge L (a power of two).
    pub origin_edge: [f32; 4],
    /// x: 1 / L; yzw: unused.
    pub inv_edge: [f32; 4],
    /// x: leaf depth D, y: maximum depth, z: particle count; w: unused.
    pub depth: [u32; 4],
}

/// One node of Zhou's node array; the children of a node are 8 consecutive nodes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq, Eq, Hash)]
pub struct OctreeNode {
    /// Level-prefixed shuffled xyz key: `(1 << 3 level) | x1y1z1 ... xlylzl`.
    pub key: u32,
    /// Node index of the parent; [`crate::octree::NONE`] for the root.
    pub parent: u32,
    /// Node index of child 0 (the 8 children are consecutive); `NONE` for a leaf.
    pub first_child: u32,
    /// The node's level (depth below the root, which is level 0).
    pub level: u32,
    /// Influence cache: first entry of the original particles whose home level
    /// is this node's level.
    pub own_start: u32,
    /// Influence cache: number of those entries.
    pub own_count: u32,
    /// Influence cache: first entry of the level-of-detail particles of this level.
    pub lod_start: u32,
    /// Influence cache: number of those LOD entries.
    pub lod_count: u32,
}

/// Constants of one SPH run (glsl/shared/types.glsl `SphParams`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct SphParams {
    /// xyz: gravity (m/s^2), w: time step (s).
    pub gravity_dt: [f32; 4],
    /// x: rest density, y: constraint relaxation (added to the gradients' squared
    /// sum), z: XSPH viscosity, w: diffusion coefficient of the concentration (m^2/s).
    pub fluid: [f32; 4],
    /// x: farthest a particle may move in one step (the velocity check), y: gap kept
    /// from every solid, z: tensile correction strength (in lambda's units),
    /// w: constraint iterations per step.
    pub limits: [f32; 4],
    /// x: solids, y: zones, z: neighbour candidates one particle may visit,
    /// w: neighbour-list entries per particle.
    pub counts: [u32; 4],
    /// xyz: the domain's min corner; a particle outside the domain is lost
    /// (removed and counted in [`SphStatus::removed`]).
    pub domain_lo: [f32; 4],
    /// xyz: the domain's max corner.
    pub domain_hi: [f32; 4],
}

/// A solid of the container (lo.w 0: box, 1: ring around a vertical axis).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct SphSolid {
    /// Box: xyz min corner; ring: x, z the axis's position, y the bottom height.
    /// w: 0 box, 1 ring.
    pub lo: [f32; 4],
    /// Box: xyz max corner; ring: x inner radius, y top height, z outer radius.
    pub hi: [f32; 4],
}

/// An inflow (lo.w 0) or sink (lo.w 1) box.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct SphZone {
    /// xyz: the box's min corner, w: 0 inflow, 1 sink.
    pub lo: [f32; 4],
    /// xyz: the box's max corner.
    pub hi: [f32; 4],
    /// Inflow: xyz the imposed velocity, w the imposed concentration (< 0: none).
    pub velocity: [f32; 4],
}

/// What the solver reports (glsl/shared/types.glsl `SphStatus`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq, Eq)]
pub struct SphStatus {
    /// x: first step with a non-finite value or a too-fast particle (`u32::MAX`: none),
    /// y: reasons seen (1 non-finite, 2 too fast); zw: unused.
    pub bad: [u32; 4],
    /// x: lost through the domain's bounds, y: taken by sinks, z: neighbour searches
    /// cut (candidates over budget or a full list), w: sum over particles of
    /// round(1e5 x compression) after the last iteration of the latest step.
    pub removed: [u32; 4],
    /// f32 bits since the last reset: x: largest speed, y: largest compression
    /// (rho / rho0 - 1 after the last iteration); zw: unused.
    pub maxima: [u32; 4],
}

/// (name, size, member offsets) of every twin, for the layout test.
pub fn layouts() -> Vec<(&'static str, usize, Vec<(&'static str, usize)>)> {
    use std::mem::{offset_of, size_of};
    vec![
        (
            "BasicRay",
            size_of::<BasicRay>(),
            vec![
                ("at", offset_of!(BasicRay, at)),
                ("sums", offset_of!(BasicRay, sums)),
            ],
        ),
        (
            "Bounds",
            size_of::<Bounds>(),
            vec![
                ("lo", offset_of!(Bounds, lo)),
                ("hi", offset_of!(Bounds, hi)),
                ("count", offset_of!(Bounds, count)),
            ],
        ),
        (
            "GridParams",
            size_of::<GridParams>(),
            vec![
                ("origin_cell", offset_of!(GridParams, origin_cell)),
                ("dims_mask", offset_of!(GridParams, dims_mask)),
                ("flags", offset_of!(GridParams, flags)),
            ],
        ),
        (
            "RenderParams",
            size_of::<RenderParams>(),
            vec![
                ("eye", offset_of!(RenderParams, eye)),
                ("right", offset_of!(RenderParams, right)),
                ("up", offset_of!(RenderParams, up)),
                ("forward", offset_of!(RenderParams, forward)),
                ("tf_domain", offset_of!(RenderParams, tf_domain)),
                ("image", offset_of!(RenderParams, image)),
                ("limits", offset_of!(RenderParams, limits)),
            ],
        ),
        (
            "OctreeParams",
            size_of::<OctreeParams>(),
            vec![
                ("origin_edge", offset_of!(OctreeParams, origin_edge)),
                ("inv_edge", offset_of!(OctreeParams, inv_edge)),
                ("depth", offset_of!(OctreeParams, depth)),
            ],
        ),
        (
            "OctreeNode",
            size_of::<OctreeNode>(),
            vec![
                ("key", offset_of!(OctreeNode, key)),
                ("parent", offset_of!(OctreeNode, parent)),
                ("first_child", offset_of!(OctreeNode, first_child)),
                ("level", offset_of!(OctreeNode, level)),
                ("own_start", offset_of!(OctreeNode, own_start)),
                ("own_count", offset_of!(OctreeNode, own_count)),
                ("lod_start", offset_of!(OctreeNode, lod_start)),
                ("lod_count", offset_of!(OctreeNode, lod_count)),
            ],
        ),
        (
            "Flags",
            size_of::<Flags>(),
            vec![
                ("ray_steps_exceeded", offset_of!(Flags, ray_steps_exceeded)),
                ("gather_exceeded", offset_of!(Flags, gather_exceeded)),
                ("walk_exceeded", offset_of!(Flags, walk_exceeded)),
                ("slab_loop_exceeded", offset_of!(Flags, slab_loop_exceeded)),
                ("lod_slabs", offset_of!(Flags, lod_slabs)),
                ("spaced_slabs", offset_of!(Flags, spaced_slabs)),
                ("work_lo", offset_of!(Flags, work_lo)),
                ("work_hi", offset_of!(Flags, work_hi)),
            ],
        ),
        (
            "TcParams",
            size_of::<TcParams>(),
            vec![
                ("switches", offset_of!(TcParams, switches)),
                ("mode", offset_of!(TcParams, mode)),
                ("lod", offset_of!(TcParams, lod)),
                ("tolerance", offset_of!(TcParams, tolerance)),
                ("segment_lo", offset_of!(TcParams, segment_lo)),
                ("segment_hi", offset_of!(TcParams, segment_hi)),
            ],
        ),
        (
            "SphParams",
            size_of::<SphParams>(),
            vec![
                ("gravity_dt", offset_of!(SphParams, gravity_dt)),
                ("fluid", offset_of!(SphParams, fluid)),
                ("limits", offset_of!(SphParams, limits)),
                ("counts", offset_of!(SphParams, counts)),
                ("domain_lo", offset_of!(SphParams, domain_lo)),
                ("domain_hi", offset_of!(SphParams, domain_hi)),
            ],
        ),
        (
            "SphSolid",
            size_of::<SphSolid>(),
            vec![
                ("lo", offset_of!(SphSolid, lo)),
                ("hi", offset_of!(SphSolid, hi)),
            ],
        ),
        (
            "SphZone",
            size_of::<SphZone>(),
            vec![
                ("lo", offset_of!(SphZone, lo)),
                ("hi", offset_of!(SphZone, hi)),
                ("velocity", offset_of!(SphZone, velocity)),
            ],
        ),
        (
            "SphStatus",
            size_of::<SphStatus>(),
            vec![
                ("bad", offset_of!(SphStatus, bad)),
                ("removed", offset_of!(SphStatus, removed)),
                ("maxima", offset_of!(SphStatus, maxima)),
            ],
        ),
    ]
}
