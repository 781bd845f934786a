//! `#[repr(C)]` twins of the structs in `glsl/shared/types.glsl`.
//! `tests/layout.rs` checks sizes and offsets against the reflected SPIR-V.

use bytemuck::{Pod, Zeroable};

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct Bounds {
    /// xyz: min of p - h; w: largest h.
    pub lo: [f32; 4],
    /// xyz: max of p + h; w: smallest h.
    pub hi: [f32; 4],
    /// x: particles reduced.
    pub count: [u32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct GridParams {
    pub origin_cell: [f32; 4],
    pub dims_mask: [u32; 4],
    pub flags: [u32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct RenderParams {
    pub eye: [f32; 4],
    pub right: [f32; 4],
    pub up: [f32; 4],
    pub forward: [f32; 4],
    pub tf_domain: [f32; 4],
    pub image: [u32; 4],
    pub limits: [u32; 4],
}

/// Where a ray of the basic raycaster resumes between passes (GPU only; the
/// host sizes and clears the buffer).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct BasicRay {
    pub at: [u32; 4],
    pub sums: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq, Eq)]
pub struct Flags {
    pub ray_steps_exceeded: u32,
    pub gather_exceeded: u32,
    pub walk_exceeded: u32,
    pub slab_loop_exceeded: u32,
    pub lod_slabs: u32,
    pub spaced_slabs: u32,
    /// Work counters (low words), indexed by [`crate::render::WorkCounter`].
    pub work_lo: [u32; 8],
    /// Their high words.
    pub work_hi: [u32; 8],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct TcParams {
    /// x: node cache, y: influence cache, z: slab cache, w: LOD (1 on, 0 off); a
    /// record only: the raycast takes the switches as specialization constants.
    pub switches: [u32; 4],
    /// x: 0 dvr, 1 iso, 2 mixed; y: packet stride in pixels.
    pub mode: [u32; 4],
    /// x: LOD bias in levels, y: iso value, z: iso opacity (mixed), w: pixel size at unit distance.
    pub lod: [f32; 4],
    /// x: the widest range of original values a LOD particle may stand for,
    /// y: the least fill of its node (from the error tolerance); z: 1 where a
    /// tolerance is set (0: the footprint rule alone); w: the error budget of
    /// adaptive spacing per ray (0: every step sampled).
    pub tolerance: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct OctreeParams {
    /// xyz: root cube origin, w: root edge L (a power of two).
    pub origin_edge: [f32; 4],
    /// x: 1 / L.
    pub inv_edge: [f32; 4],
    /// x: leaf depth D, y: maximum depth, z: particle count.
    pub depth: [u32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq, Eq, Hash)]
pub struct OctreeNode {
    pub key: u32,
    pub parent: u32,
    pub first_child: u32,
    pub level: u32,
    pub own_start: u32,
    pub own_count: u32,
    pub lod_start: u32,
    pub lod_count: u32,
}

/// Constants of one SPH run (glsl/shared/types.glsl `SphParams`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct SphParams {
    /// xyz: gravity, w: time step.
    pub gravity_dt: [f32; 4],
    /// x: rest density, y: constraint relaxation, z: XSPH viscosity, w: diffusion coefficient.
    pub fluid: [f32; 4],
    /// x: farthest move per step, y: gap kept from solids, z: tensile correction strength, w: constraint iterations.
    pub limits: [f32; 4],
    /// x: solids, y: zones, z: neighbour candidates per particle.
    pub counts: [u32; 4],
    pub domain_lo: [f32; 4],
    pub domain_hi: [f32; 4],
}

/// A solid of the container (lo.w 0: box, 1: ring around a vertical axis).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct SphSolid {
    pub lo: [f32; 4],
    pub hi: [f32; 4],
}

/// An inflow (lo.w 0) or sink (lo.w 1) box.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct SphZone {
    pub lo: [f32; 4],
    pub hi: [f32; 4],
    /// xyz: imposed velocity, w: imposed concentration (< 0: none).
    pub velocity: [f32; 4],
}

/// What the solver reports (glsl/shared/types.glsl `SphStatus`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq, Eq)]
pub struct SphStatus {
    /// x: first bad step (u32::MAX: none), y: reasons (1 non-finite, 2 too fast).
    pub bad: [u32; 4],
    /// x: lost through the domain's bounds, y: taken by sinks, z: neighbour loops cut.
    pub removed: [u32; 4],
    /// f32 bits: x: largest speed, y: largest compression.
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
