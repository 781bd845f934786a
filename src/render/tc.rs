//! The `tc` method: the topology-cached raycaster (`glsl/raycast/tc.comp`) on
//! the octree that `octree/` rebuilds on the GPU every frame. One switch per
//! mechanism, each removing exactly that one (Table 1's columns).

use super::basic::FrameTarget;
use super::{Image, RenderMode, RenderReport, RenderSettings};
use crate::data::particles::GpuParticles;
use crate::data::particles::ParticleSet;
use crate::error::{Error, Result};
use crate::gpu::types::TcParams;
use crate::gpu::{Buffer, ComputeStage, Context, GpuTimer};
use crate::octree::{self, Octree, OctreePipelines};
use ash::vk;
use std::cell::RefCell;
use std::rc::Rc;

/// Which of the paper's mechanisms are on.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TcSwitches {
    /// Node cache (section 4): a subgroup walks to its slab's corner nodes once
    /// and keeps them in registers; off: every ray walks the tree on its own.
    pub node_cache: bool,
    /// Influence cache: each node lists the particles of its level whose supports
    /// overlap it; off: a sample reads the home lists of every node within reach.
    pub influence_cache: bool,
    /// Slab cache (section 6): the subgroup reads each cached list once for the
    /// whole slab; off: each sample reads its particles on its own.
    pub slab_cache: bool,
    /// Level of detail (section 4.3): a slab whose footprint outgrows the leaves
    /// reads a coarser level's LOD particles; off: always the leaf level.
    pub lod: bool,
    /// Levels coarser (> 0) or finer (< 0) than the slab's footprint asks for.
    pub lod_bias: f32,
    /// The error tc's approximations may add to a pixel's colour and opacity
    /// (0-1; ARCHITECTURE.md). Adaptive spacing (DVR): a slab samples every
    /// second step where the change of each ray's samples predicts an error
    /// within what is left of this budget. LOD: a slab reads the coarsest
    /// level, from [`LOD_SEARCH_COARSER`] levels coarser than the footprint
    /// rule down to the leaves, whose corner nodes exist and are
    /// filled to at least 1 - `tolerance`, and every LOD particle they list
    /// stands for values within `tolerance` x the domain's width and comes
    /// from a node as full (the leaves where none passes). 0 is
    /// exact (as `lod: false`; so is a negative value or NaN); infinity is
    /// the paper's footprint rule alone, every step sampled.
    pub tolerance: f32,
}

/// The default error tolerance of tc ([`TcSwitches::tolerance`]): at it, at
/// most 1 % of the covered pixels of the built-in scenes (1x to 16x their
/// camera distance) and of STABILITY.md's regimes are off by more than 3 %
/// (BENCHMARKS.md, STABILITY.md).
pub const DEFAULT_TOLERANCE: f32 = 0.02;

/// Levels coarser than the footprint rule (and `lod_bias`) at which a slab's
/// level search starts when a finite tolerance checks it: the check then
/// refines level by level down to the first that passes, so a loose tolerance
/// reads as coarse as `--lod-bias 3` where the field allows it. A tight one
/// reads what it read from the footprint rule's level: a coarser level's
/// LOD particles stand for the values of a finer one's together, so its
/// value check fails wherever the finer one's does.
pub const LOD_SEARCH_COARSER: f32 = 3.0;

impl Default for TcSwitches {
    fn default() -> Self {
        TcSwitches {
            node_cache: true,
            influence_cache: true,
            slab_cache: true,
            lod: true,
            lod_bias: 0.0,
            tolerance: DEFAULT_TOLERANCE,
        }
    }
}

impl TcSwitches {
    /// Whether the tolerance checks LOD slab by slab: LOD on and a finite
    /// tolerance above 0 (0 is exact, infinity the footprint rule alone).
    pub fn tolerance_checks_lod(&self) -> bool {
        self.lod && self.tolerance > 0.0 && self.tolerance.is_finite()
    }

    /// The level bias a slab starts its level search at: `lod_bias`, plus
    /// [`LOD_SEARCH_COARSER`] where a finite tolerance refines it.
    pub fn search_bias(&self) -> f32 {
        self.lod_bias
            + if self.tolerance_checks_lod() {
                LOD_SEARCH_COARSER
            } else {
                0.0
            }
    }

    /// Every mechanism on, no approximation: no LOD, every step sampled
    /// (`--tolerance 0`). The image matches the reference to f32 rounding.
    pub fn exact() -> Self {
        TcSwitches {
            tolerance: 0.0,
            ..TcSwitches::default()
        }
    }

    /// Table 1's columns: tc, then each mechanism removed on its own
    /// (node cache, influence cache, slab cache, LOD).
    pub fn table1() -> [TcSwitches; 5] {
        let on = TcSwitches::default();
        [
            on,
            TcSwitches {
                node_cache: false,
                ..on
            },
            TcSwitches {
                influence_cache: false,
                ..on
            },
            TcSwitches {
                slab_cache: false,
                ..on
            },
            TcSwitches { lod: false, ..on },
        ]
    }

    /// The method's name as Table 1 spells it: `tc`, `tc --no-node-cache`, ...
    pub fn label(&self) -> String {
        let mut s = String::from("tc");
        for (on, name) in [
            (self.node_cache, "--no-node-cache"),
            (self.influence_cache, "--no-influence-cache"),
            (self.slab_cache, "--no-slab-cache"),
            (self.lod, "--no-lod"),
        ] {
            if !on {
                s.push(' ');
                s.push_str(name);
            }
        }
        if self.lod && self.lod_bias != 0.0 {
            s.push_str(&format!(" --lod-bias {}", self.lod_bias));
        }
        if self.lod && self.tolerance != DEFAULT_TOLERANCE {
            s.push_str(&format!(" --tolerance {}", self.tolerance));
        }
        s
    }
}

/// Slab shape: rays per packet edge and slices per slab (specialization constants).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct SlabShape {
    /// Rays per packet edge: a slab is `edge` x `edge` rays (2..=16;
    /// specialization constant 0).
    pub edge: u32,
    /// Samples per ray in one slab (1..=[`MAX_SLICES`]; specialization constant 1).
    pub slices: u32,
}

impl Default for SlabShape {
    fn default() -> Self {
        SlabShape { edge: 8, slices: 3 }
    }
}

/// The `tc` raycaster of one slab shape: the octree build's pipelines and one
/// raycast variant per set of switches.
pub struct TcRenderer {
    /// Shared between renderers of different slab shapes (the slab sweep).
    pub octree: Rc<OctreePipelines>,
    /// One raycast pipeline per set of switches, compiled on first use: the
    /// switches are specialization constants, so each variant holds only the
    /// code of its own mechanisms (on a CPU driver a branch not taken still
    /// costs its instructions).
    variants: RefCell<Vec<(u32, Rc<ComputeStage>)>>,
    /// The slab shape every variant is compiled for.
    pub shape: SlabShape,
    /// Rays each invocation carries; `None`: [`rays_per_invocation`] picks
    /// them from the device's subgroup size (see [`TcRenderer::set_rays_per_invocation`]).
    rays_per_lane: Option<u32>,
    /// raycast/packet_rect: pass 0's rectangle of packets.
    packet_rect: ComputeStage,
}

pub use super::{MAX_PASSES, PASS_BUDGET};
/// The entry of [`TcTarget::unfinished`] that holds pass 0's dispatch (its last).
pub const PACKET_RECT_ENTRY: u32 = MAX_PASSES;
/// Passes recorded per submission.
pub const PASSES_PER_SUBMIT: u32 = 16;

/// The part of every ray one rank of a sort-last render casts (`mpirun`,
/// src/app/ranks.rs): only the samples whose points lie in the half-open box
/// `lo <= x < hi` (boxes that tile space give each sample to exactly one
/// rank), each ray starting from the opacity `incoming` it brought from the
/// boxes in front, so that early termination stops it where a whole ray
/// would stop. The image it leaves holds the segment's premultiplied colour
/// and the opacity after it.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    /// The box's low corner (inclusive).
    pub lo: [f32; 3],
    /// The box's high corner (exclusive).
    pub hi: [f32; 3],
    /// Per pixel (row major), the opacity its ray has on entering the box.
    pub incoming: Vec<f32>,
}

impl Segment {
    /// The image of this segment where no sample adds anything: no colour,
    /// each ray's incoming opacity (what the cast starts from, and what a
    /// segment no particle reaches leaves).
    pub fn pass_through(&self, width: u32, height: u32) -> Image {
        Image {
            width,
            height,
            pixels: self.incoming.iter().map(|&a| [0.0, 0.0, 0.0, a]).collect(),
        }
    }
}

/// Adds `more` to `into`, where a message differs from one there only by
/// its first number (a count, as "tc: 87 subgroups paused ...") adding the
/// counts: the fallbacks of a split render's chunks as one frame's.
fn merge_counted(into: &mut Vec<String>, more: Vec<String>) {
    let split = |s: &str| -> (String, Option<u64>) {
        let start = s.find(|c: char| c.is_ascii_digit());
        match start {
            Some(i) => {
                let end = s[i..]
                    .find(|c: char| !c.is_ascii_digit())
                    .map_or(s.len(), |e| i + e);
                (format!("{}#{}", &s[..i], &s[end..]), s[i..end].parse().ok())
            }
            None => (s.to_string(), None),
        }
    };
    for m in more {
        let (key, n) = split(&m);
        match into.iter_mut().find(|f| split(f).0 == key) {
            Some(f) => {
                if let (Some(a), Some(b)) = (split(f).1, n) {
                    *f = key.replacen('#', &(a + b).to_string(), 1);
                }
            }
            None => into.push(m),
        }
    }
}

/// Segment images in visibility order, composited (sort-last ranks or
/// chunks): each holds
/// its segment's premultiplied colour (its rays started from the opacity of
/// those in front, so the colours add) and the opacity after it, so the
/// last one's is the whole ray's.
pub fn composite_in_order(parts: &[&Image]) -> Option<Image> {
    let last = parts.last()?;
    let mut out = Image {
        width: last.width,
        height: last.height,
        pixels: last.pixels.clone(),
    };
    for (i, px) in out.pixels.iter_mut().enumerate() {
        let mut rgb = [0f32; 3];
        for part in parts {
            let p = part.pixels[i];
            for c in 0..3 {
                rgb[c] += p[c];
            }
        }
        px[..3].copy_from_slice(&rgb);
    }
    Some(out)
}

/// The per-frame buffers of `tc` besides the octree.
pub struct TcTarget {
    /// The image, params, transfer table and flags of the frame.
    pub frame: FrameTarget,
    /// The frame's [`TcParams`] (switches, mode, LOD and tolerance).
    pub params: Buffer,
    /// Per ray (16 bytes): where its subgroup's traversal resumes, and in iso
    /// and mixed modes its previous sample (glsl/raycast/tc.comp, `TcRays`).
    pub rays: Buffer,
    /// Per pass p: `VkDispatchIndirectCommand` (x = packets still unfinished
    /// after pass p, 1, 1) and a pad word; pass p + 1 dispatches that many.
    /// Then, at [`PACKET_RECT_ENTRY`], pass 0's: the rectangle of packets
    /// whose rays may meet the particles ([`packet_rect`]) and in its fourth
    /// word its first packet (x | y << 16).
    pub unfinished: Buffer,
    /// Two lists of unfinished packets (pass p writes list p % 2, pass p + 1
    /// reads it), then per packet the last pass + 1 that listed it (DVR lists
    /// a packet from its first unfinished subgroup, with no barrier).
    pub active: Buffer,
    /// Slots for slabs paused between two rounds of references (DVR): a
    /// counter, then per slot and invocation the rounds done and the partial
    /// sums (`TcPartial`). Sized for `PAUSE_SLOTS` subgroups at any slab depth;
    /// a slab that finds no slot left runs whole and is reported if cut.
    pub partial: Buffer,
    /// Per pixel, the distance along its ray where the host's opaque surface
    /// ends it (`embed/depth_limit.comp`); one [`NO_RAY_LIMIT`] unless
    /// [`TcTarget::limit_rays_per_pixel`] made it one per pixel.
    pub ray_limit: Buffer,
    /// Whether [`TcTarget::ray_limit`] holds one value per pixel.
    pub ray_limit_per_pixel: bool,
    /// The segment box of a sort-last rank ([`Segment`]); `None` casts
    /// whole rays into a cleared image.
    pub segment: std::cell::Cell<Option<([f32; 3], [f32; 3])>>,
    /// Packets across and down the image (rounded up), [`TcTarget::stride`]
    /// pixels apart.
    pub packets: [u32; 2],
    /// Pixels between packets: the slab edge, or 2 fewer in iso and mixed
    /// modes, whose border rays overlap the neighbouring packets for gradients.
    pub stride: u32,
}

/// The ray limit of a pixel with no opaque surface behind it (finite: drivers
/// may compile a shader's floats as finite).
pub const NO_RAY_LIMIT: f32 = 3.0e38;

/// Subgroups of a frame that may pause inside a slab (`TcTarget::partial`).
pub const PAUSE_SLOTS: u32 = 128;
/// The deepest slab a [`SlabShape`] may have (slices per slab).
pub const MAX_SLICES: u32 = 16;

/// The most rays one invocation of tc may carry.
pub const MAX_RAYS_PER_INVOCATION: u32 = 8;

/// Frames with fewer rays cast with one ray per invocation ([`rays_per_invocation`]).
pub const WIDE_FRAME_RAYS: u64 = 1 << 17;

/// Rays a subgroup of tc carries at least ([`rays_per_invocation`]).
pub const SUBGROUP_RAYS: u32 = 16;

/// Rays per invocation of tc's cast (specialization constant 13): as many as
/// make a subgroup carry [`SUBGROUP_RAYS`] rays, so that a node-cache fill
/// and its reads of the lists serve a 4x4 block of rays on a narrow SIMD
/// (lavapipe's 8 lanes: 2 rays each) as on a GPU (16 lanes or more: 1). A
/// wider block serves more rays per fill but tests each kept particle at
/// more rays it misses: on lavapipe at 800x600, 32 rays per subgroup cast
/// 1.0-1.25x faster than 16 and tested 3.3-4.5 candidates per useful pair
/// against 2.1-2.9 (ARCHITECTURE.md).
/// Only where every subgroup has the device's one size, the packet's rays
/// divide evenly, a workgroup keeps at least one full subgroup and an
/// invocation's samples fit the 32 bits of its live mask; and only for frames
/// of at least [`WIDE_FRAME_RAYS`] rays: the wider variant's code takes
/// longer to compile (on lavapipe about 0.6-0.9 s more, once per machine
/// with Mesa's shader cache), which a small frame's cast does not win back.
pub fn rays_per_invocation(
    shape: SlabShape,
    info: &crate::gpu::DeviceInfo,
    frame_rays: u64,
) -> u32 {
    let size = info.subgroup_size.max(1);
    if info.min_subgroup_size != info.max_subgroup_size || frame_rays < WIDE_FRAME_RAYS {
        return 1;
    }
    let mut r = (SUBGROUP_RAYS / size).clamp(1, MAX_RAYS_PER_INVOCATION);
    while r > 1 && !rays_per_invocation_fits(shape, size, r) {
        r /= 2;
    }
    r
}

/// Whether invocations of `r` rays each divide the packet into whole
/// subgroups' worth of invocations with at most 32 samples each.
fn rays_per_invocation_fits(shape: SlabShape, subgroup_size: u32, r: u32) -> bool {
    let rays = shape.edge * shape.edge;
    r.is_power_of_two()
        && r <= MAX_RAYS_PER_INVOCATION
        && rays % r == 0
        && (r == 1 || rays / r >= subgroup_size)
        && r * shape.slices <= 32
}

/// CPU twin of raycast/packet_rect.comp: the packets pass 0 runs, as
/// (first x, first y, count x, count y), for the particles' box `lo..hi`
/// (`Bounds`), on a target of `packets` packets `stride` pixels apart. All
/// of them where the box does not lie wholly in front of the eye.
pub fn packet_rect(
    lo: [f32; 3],
    hi: [f32; 3],
    settings: &RenderSettings,
    packets: [u32; 2],
    stride: u32,
) -> Result<[u32; 4]> {
    let basis = settings.camera.basis()?;
    let all = [0, 0, packets[0], packets[1]];
    let (w, h) = (settings.width as f64, settings.height as f64);
    let (mut p_lo, mut p_hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for c in 0..8 {
        let x = glam::DVec3::new(
            if c & 1 != 0 { hi[0] } else { lo[0] } as f64,
            if c & 2 != 0 { hi[1] } else { lo[1] } as f64,
            if c & 4 != 0 { hi[2] } else { lo[2] } as f64,
        );
        let Some((px, _)) = basis.project(x, settings.width, settings.height) else {
            return Ok(all);
        };
        for a in 0..2 {
            p_lo[a] = p_lo[a].min(px[a]);
            p_hi[a] = p_hi[a].max(px[a]);
        }
    }
    if p_hi[0] < -2.0 || p_hi[1] < -2.0 || p_lo[0] > w + 1.0 || p_lo[1] > h + 1.0 {
        return Ok([0, 0, 0, 0]);
    }
    let size = [w, h];
    let mut out = [0u32; 4];
    for a in 0..2 {
        let p0 = (p_lo[a].floor() - 1.0).clamp(0.0, size[a] - 1.0) as u32;
        let p1 = (p_hi[a].ceil() + 1.0).clamp(0.0, size[a] - 1.0) as u32;
        let k0 = p0 / stride;
        let k1 = (p1 / stride).min(packets[a] - 1);
        out[a] = k0;
        out[2 + a] = k1 - k0 + 1;
    }
    Ok(out)
}

/// Packet stride of a render mode: iso and mixed packets overlap by one ray on each side.
pub fn packet_stride(edge: u32, mode: RenderMode) -> u32 {
    if mode.is_volume() {
        edge
    } else {
        edge - 2
    }
}

impl TcTarget {
    /// Allocates the buffers of a `width` x `height` frame in `mode`, for slabs
    /// `edge` rays wide.
    pub fn new(
        ctx: &Context,
        width: u32,
        height: u32,
        edge: u32,
        mode: RenderMode,
    ) -> Result<Self> {
        let stride = packet_stride(edge, mode);
        let packets = [width.div_ceil(stride), height.div_ceil(stride)];
        let rays = packets[0] as u64 * packets[1] as u64 * (edge * edge) as u64;
        Ok(TcTarget {
            frame: FrameTarget::new(ctx, width, height)?,
            params: ctx.storage_buffer("tc params", std::mem::size_of::<TcParams>() as u64)?,
            rays: ctx.storage_buffer("tc ray state", rays * 16)?,
            unfinished: ctx.storage_buffer(
                "tc unfinished packets per pass",
                (PACKET_RECT_ENTRY as u64 + 1) * 16,
            )?,
            active: ctx.storage_buffer(
                "tc unfinished packet lists",
                3 * packets[0] as u64 * packets[1] as u64 * 4,
            )?,
            partial: ctx.storage_buffer(
                "tc paused slab sums",
                4 * (1 + PAUSE_SLOTS as u64
                    * ctx.info().max_subgroup_size.max(1) as u64
                    * (1 + 2 * MAX_SLICES as u64 * MAX_RAYS_PER_INVOCATION as u64)),
            )?,
            ray_limit: ctx
                .upload_buffer("tc ray limit (none)", bytemuck::bytes_of(&NO_RAY_LIMIT))?,
            ray_limit_per_pixel: false,
            segment: std::cell::Cell::new(None),
            packets,
            stride,
        })
    }

    /// Gives every pixel its own ray limit (a buffer of `width * height`
    /// floats, written by the embedding's depth pass), for a host that ends
    /// the volume at its opaque geometry.
    pub fn limit_rays_per_pixel(&mut self, ctx: &Context) -> Result<()> {
        let pixels = self.frame.width as u64 * self.frame.height as u64;
        self.ray_limit = ctx.storage_buffer("tc ray limit per pixel", pixels * 4)?;
        self.ray_limit_per_pixel = true;
        Ok(())
    }

    /// Subgroups of the last frame that paused inside a slab (each once, however often).
    pub fn paused_subgroups(&self, ctx: &Context) -> Result<u32> {
        let word = ctx.read_buffer(&self.partial, 0, 4)?;
        Ok(bytemuck::pod_read_unaligned(&word))
    }

    /// Bytes of GPU memory the target holds, frame included.
    pub fn bytes(&self) -> u64 {
        self.frame.bytes()
            + self.params.size()
            + self.rays.size()
            + self.unfinished.size()
            + self.active.size()
            + self.partial.size()
            + self.ray_limit.size()
    }
}

/// Specialization constants (SpecId, value) of a raycast variant with the
/// default kernel (Wendland C2) and interpolant (Shepard); see
/// [`specialization_with_kernel`].
pub fn specialization(
    shape: SlabShape,
    switches: &TcSwitches,
    mode: RenderMode,
) -> [(u32, u32); 10] {
    specialization_with_kernel(
        shape,
        switches,
        mode,
        crate::Kernel::WendlandC2,
        crate::Interpolant::Shepard,
    )
}

/// Specialization constants (SpecId, value) of a raycast variant: slab shape,
/// workgroup size, the four switches, the render mode, the kernel and the
/// interpolant.
pub fn specialization_with_kernel(
    shape: SlabShape,
    switches: &TcSwitches,
    mode: RenderMode,
    kernel: crate::Kernel,
    interpolant: crate::Interpolant,
) -> [(u32, u32); 10] {
    [
        (0, shape.edge),
        (1, shape.slices),
        (3, shape.edge * shape.edge),
        (4, switches.node_cache as u32),
        (5, switches.influence_cache as u32),
        (6, switches.slab_cache as u32),
        (7, switches.lod as u32),
        (8, mode.code()),
        (9, kernel.gpu_id()),
        (10, interpolant.gpu_id()),
    ]
}

/// Whether the error tolerance refuses LOD on every slab of this built
/// tree: [`LodCheck::refuses`] on the tree's buffers, read back once.
/// False where no tolerance is set (the footprint rule alone) or LOD is off
/// (and nothing is read).
pub fn tolerance_refuses_lod(
    ctx: &Context,
    tree: &Octree,
    settings: &RenderSettings,
    switches: &TcSwitches,
) -> Result<bool> {
    if !switches.tolerance_checks_lod() {
        return Ok(false);
    }
    Ok(LodCheck::read(ctx, tree)?.refuses(settings, switches))
}

/// A built tree's node array and LOD buffers, read back to test on the host
/// whether an error tolerance can let any slab read LOD (one read serves
/// every tolerance and transfer domain tested on the tree).
pub struct LodCheck {
    nodes: Vec<crate::gpu::types::OctreeNode>,
    /// Per internal node: (fill, near fill).
    fill: Vec<[f32; 2]>,
    /// Per internal node: the (min, max) of the original values in reach.
    range: Vec<[f32; 2]>,
    lod_entries: Vec<u32>,
}

impl LodCheck {
    /// Reads `tree`'s buffers back (after its build has completed).
    pub fn read(ctx: &Context, tree: &Octree) -> Result<Self> {
        let counters = tree.read_counters(ctx)?;
        let internal =
            (counters[octree::counter::INTERNAL] as usize).min(tree.capacities.internal as usize);
        if internal == 0 {
            return Ok(Self {
                nodes: Vec::new(),
                fill: Vec::new(),
                range: Vec::new(),
                lod_entries: Vec::new(),
            });
        }
        let nodes = (counters[octree::counter::NODES] as usize).min(1 + 8 * internal);
        let lod_entries = (counters[octree::counter::LOD_ENTRIES] as usize)
            .min(tree.capacities.lod_entries as usize);
        Ok(Self {
            nodes: ctx.read_pod(&tree.nodes, nodes)?,
            fill: ctx.read_pod(&tree.lod_fill, internal)?,
            range: ctx.read_pod(&tree.lod_range, internal)?,
            lod_entries: ctx.read_pod(&tree.lod_entry_values, lod_entries)?,
        })
    }

    /// Whether the tolerance of `switches` refuses LOD on every slab: no
    /// node passes the part of the slab check (`lod_within_tolerance` in
    /// raycast/tc.comp) that is its own. That part: an internal node with a
    /// near fill of at least 1 - E, 1 to 64 LOD particles listed, each from
    /// a node at least that full, their value ranges together within E x
    /// the transfer function's domain. A slab reads a level only where
    /// every corner node of its box passes it, so where no node does the
    /// variant without LOD renders the same image and skips the checks each
    /// slab would make and fail (at every level of its search). False where
    /// no tolerance is set or LOD is off.
    // (Negated comparisons on purpose: a NaN fill fails, as in the shader.)
    pub fn refuses(&self, settings: &RenderSettings, switches: &TcSwitches) -> bool {
        if !switches.tolerance_checks_lod() {
            return false;
        }
        let e = switches.tolerance;
        // The shader's thresholds (tc_params: tolerance.x and .y), in f32.
        let [lo, hi] = settings.transfer.domain;
        let (widest, least_fill) = (e * (hi - lo).abs(), 1.0 - e);
        let passes = |n: &crate::gpu::types::OctreeNode| -> bool {
            if n.first_child == octree::NONE {
                return false;
            }
            let near = self
                .fill
                .get(((n.first_child - 1) / 8) as usize)
                .map_or(0.0, |f| f[1]);
            if !(near >= least_fill) || n.lod_count == 0 || n.lod_count > 64 {
                return false;
            }
            let (start, count) = (n.lod_start as usize, n.lod_count as usize);
            let Some(list) = self.lod_entries.get(start..start + count) else {
                return false;
            };
            let mut reach = [f32::MAX, f32::MIN];
            for &v in list {
                let j = (v & !octree::HOME_FLAG) as usize;
                let (Some(f), Some(r)) = (self.fill.get(j), self.range.get(j)) else {
                    return false;
                };
                if !(f[0] >= least_fill) {
                    return false;
                }
                reach = [reach[0].min(r[0]), reach[1].max(r[1])];
            }
            reach[1] - reach[0] <= widest
        };
        !self.nodes.iter().any(passes)
    }
}

/// Whether LOD provably cannot engage for these particles and this camera:
/// no slab's footprint (SLAB_EDGE rays wide at the farthest corner of the
/// particles' box, or SLICES samples deep), scaled by the level search's
/// start ([`TcSwitches::search_bias`]), is larger than a leaf, so every
/// slab's LOD level is the leaf level.
/// The LOD variant would then render exactly what the variant without LOD
/// renders, only paying for its LOD code (which a CPU driver runs masked).
pub fn lod_cannot_engage(
    set: &ParticleSet,
    settings: &RenderSettings,
    switches: &TcSwitches,
    shape: SlabShape,
    leaf_edge: f32,
) -> bool {
    if !switches.lod || set.is_empty() {
        return true;
    }
    let Ok(basis) = settings.camera.basis() else {
        return false;
    };
    // Samples lie inside the box of all supports; its farthest corner bounds t.
    let mut lo = glam::DVec3::splat(f64::INFINITY);
    let mut hi = glam::DVec3::splat(f64::NEG_INFINITY);
    for (p, h) in set.positions.iter().zip(&set.support) {
        let p = glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        lo = lo.min(p - *h as f64);
        hi = hi.max(p + *h as f64);
    }
    let far = (0..8)
        .map(|c| {
            let corner = glam::DVec3::new(
                if c & 1 != 0 { hi.x } else { lo.x },
                if c & 2 != 0 { hi.y } else { lo.y },
                if c & 4 != 0 { hi.z } else { lo.z },
            );
            (corner - basis.eye).length()
        })
        .fold(0.0, f64::max);
    // The shader's slab footprint: SLAB_EDGE rays a pixel's footprint apart, or SLICES steps deep.
    let lateral = shape.edge as f64 * basis.pixel_footprint(far, settings.height);
    let depth = shape.slices as f64 * settings.step as f64;
    let slab = lateral.max(depth);
    let want = slab * 2f64.powf(switches.search_bias() as f64);
    // A margin for f32 rounding in the shader's comparison.
    (leaf_edge as f64) > 1.01 * want
}

impl TcRenderer {
    /// A renderer of the default slab shape (8x8x3) with its own octree pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        Self::with_shape(ctx, SlabShape::default())
    }

    /// A renderer of slab shape `shape` with its own octree pipelines.
    pub fn with_shape(ctx: &Context, shape: SlabShape) -> Result<Self> {
        Self::with_shape_and_octree(ctx, shape, Rc::new(OctreePipelines::new(ctx)?))
    }

    /// A renderer of another slab shape that reuses these octree pipelines.
    pub fn with_shape_and_octree(
        ctx: &Context,
        shape: SlabShape,
        octree: Rc<OctreePipelines>,
    ) -> Result<Self> {
        if ctx.info().min_subgroup_size < crate::octree::CHUNK {
            return Err(Error::Unsupported(format!(
                "tc keeps its key stack in registers across a subgroup and reads a chunk of 8 references per invocation group, so it needs subgroups of at least 8 invocations; {} may use {}",
                ctx.info().name,
                ctx.info().min_subgroup_size
            )));
        }
        if !(2..=16).contains(&shape.edge)
            || !(1..=MAX_SLICES).contains(&shape.slices)
            || shape.edge * shape.edge > ctx.info().max_workgroup_invocations
        {
            return Err(Error::Invalid(format!(
                "slab {}x{}x{} is outside 2..16 rays per edge and 1..16 slices",
                shape.edge, shape.edge, shape.slices
            )));
        }
        // No pipeline is built here: each variant is compiled when a frame
        // first needs it (a frame where LOD cannot engage never builds the LOD one).
        Ok(TcRenderer {
            octree,
            variants: RefCell::new(Vec::new()),
            shape,
            rays_per_lane: None,
            packet_rect: ComputeStage::new(ctx, "raycast/packet_rect", &[])?,
        })
    }

    /// Rays each invocation of the cast carries: `None` lets the device's
    /// subgroup size pick ([`rays_per_invocation`]: 2 on lavapipe, 1 on
    /// GPUs with subgroups of 16 or more). Any other count renders the same
    /// image; it is for profiling and for testing the GPU layout on a CPU driver.
    pub fn set_rays_per_invocation(&mut self, ctx: &Context, rays: Option<u32>) -> Result<()> {
        if let Some(r) = rays {
            let info = ctx.info();
            if info.min_subgroup_size != info.max_subgroup_size && r != 1 {
                return Err(Error::Unsupported(format!(
                    "{} may vary its subgroup size, so tc's invocations carry one ray each",
                    info.name
                )));
            }
            if !rays_per_invocation_fits(self.shape, info.subgroup_size.max(1), r) {
                return Err(Error::Invalid(format!(
                    "{r} rays per invocation do not fit a {}x{}x{} slab on subgroups of {}: a power of two up to {MAX_RAYS_PER_INVOCATION} that divides the packet's rays, leaves a subgroup's worth of invocations and at most 32 samples per invocation",
                    self.shape.edge, self.shape.edge, self.shape.slices, info.subgroup_size
                )));
            }
        }
        self.rays_per_lane = rays;
        self.variants.borrow_mut().clear();
        Ok(())
    }

    /// Rays each invocation of this renderer's cast carries on `ctx`'s
    /// device, for a frame of `frame_rays` rays.
    pub fn rays_per_invocation(&self, ctx: &Context, frame_rays: u64) -> u32 {
        self.rays_per_lane
            .unwrap_or_else(|| rays_per_invocation(self.shape, ctx.info(), frame_rays))
    }

    /// The raycast pipeline of these switches, render mode, kernel,
    /// interpolant and projection (`ortho`; compiled on first use).
    #[allow(clippy::too_many_arguments)]
    pub fn variant(
        &self,
        ctx: &Context,
        switches: &TcSwitches,
        mode: RenderMode,
        kernel: crate::Kernel,
        interpolant: crate::Interpolant,
        ortho: bool,
        entry_copies: bool,
        frame_rays: u64,
    ) -> Result<Rc<ComputeStage>> {
        // A tolerance of 0 allows no LOD error: the variant without LOD.
        let switches = &TcSwitches {
            lod: switches.lod && switches.tolerance > 0.0,
            ..*switches
        };
        let rays_per_lane = self.rays_per_invocation(ctx, frame_rays);
        if self.shape.edge < 4 && !mode.is_volume() {
            return Err(Error::Invalid(
                "iso and mixed modes need a slab edge of at least 4 rays".into(),
            ));
        }
        let key = switches.node_cache as u32
            | (switches.influence_cache as u32) << 1
            | (switches.slab_cache as u32) << 2
            | (switches.lod as u32) << 3
            | mode.code() << 4
            | kernel.gpu_id() << 6 // three bits: six kernels
            | interpolant.gpu_id() << 9
            | (entry_copies as u32) << 10
            | (ortho as u32) << 11
            | rays_per_lane << 12;
        if let Some((_, stage)) = self.variants.borrow().iter().find(|(k, _)| *k == key) {
            return Ok(stage.clone());
        }
        let mut spec =
            specialization_with_kernel(self.shape, switches, mode, kernel, interpolant).to_vec();
        let info = ctx.info();
        if info.min_subgroup_size == info.max_subgroup_size {
            spec.push((11, info.subgroup_size.min(64) / crate::octree::CHUNK));
        }
        spec.push((13, rays_per_lane));
        for (id, value) in spec.iter_mut() {
            if *id == 3 {
                *value = self.shape.edge * self.shape.edge / rays_per_lane;
            }
        }
        spec.push((12, entry_copies as u32));
        spec.push((14, ortho as u32));
        let stage = Rc::new(ComputeStage::new(ctx, "raycast/tc", &spec)?);
        self.variants.borrow_mut().push((key, stage.clone()));
        Ok(stage)
    }

    /// Records a frame's setup into `cmd`: the frame's settings (camera,
    /// transfer function, flags) and tc's parameter block, then a barrier.
    pub fn record_frame_setup(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        target: &TcTarget,
        settings: &RenderSettings,
        switches: &TcSwitches,
    ) -> Result<()> {
        target.frame.record_update(ctx, cmd, settings)?;
        let params = self.tc_params(settings, switches, target.segment.get());
        unsafe {
            ctx.device()
                .cmd_update_buffer(cmd, target.params.raw(), 0, bytemuck::bytes_of(&params))
        };
        ctx.compute_barrier(cmd);
        Ok(())
    }

    fn tc_params(
        &self,
        settings: &RenderSettings,
        switches: &TcSwitches,
        segment: Option<([f32; 3], [f32; 3])>,
    ) -> TcParams {
        let (segment_lo, segment_hi) = match segment {
            Some((lo, hi)) => ([lo[0], lo[1], lo[2], 1.0], [hi[0], hi[1], hi[2], 1.0]),
            None => ([0.0; 4], [0.0; 4]),
        };
        let on = |b: bool| b as u32;
        // (lod.w: the rays' spacing at unit distance, or, orthographic, everywhere.)
        let pixel = if settings.camera.ortho {
            settings.pixel_footprint(1.0)
        } else {
            settings.pixel_angle()
        };
        TcParams {
            switches: [
                on(switches.node_cache),
                on(switches.influence_cache),
                on(switches.slab_cache),
                on(switches.lod),
            ],
            mode: [
                settings.mode.code(),
                packet_stride(self.shape.edge, settings.mode),
                0,
                max_step_contribution(settings).to_bits(),
            ],
            lod: [
                switches.search_bias(),
                settings.iso_value,
                settings.iso_opacity,
                pixel as f32,
            ],
            tolerance: {
                let [lo, hi] = settings.transfer.domain;
                let e = switches.tolerance.max(0.0);
                let checked = e.is_finite() as u32 as f32;
                // (w: the error budget of adaptive spacing, a share of full
                // colour and opacity; 0, every step sampled, where LOD is off
                // or the tolerance infinite: the paper's rule alone.)
                let budget = if switches.lod && e.is_finite() {
                    e
                } else {
                    0.0
                };
                [e * (hi - lo).abs(), 1.0 - e, checked, budget]
            },
            segment_lo,
            segment_hi,
        }
    }

    /// Records raycast passes `first..first + count` of a built tree into `cmd`.
    /// Pass 0 runs every packet; each later pass only the packets the pass
    /// before left unfinished (an indirect dispatch of its count), so finished
    /// packets cost nothing. Pass `first` reads the count pass `first - 1`
    /// wrote, which an earlier submission may have recorded.
    #[allow(clippy::too_many_arguments)]
    pub fn record_cast(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        particles: &GpuParticles,
        tree: &Octree,
        target: &TcTarget,
        stage: &ComputeStage,
        first: u32,
        count: u32,
    ) {
        let f = &target.frame;
        let buffers = [
            &tree.params,
            &tree.nodes,
            &tree.neighbours,
            &tree.entry_values,
            &particles.pos_h,
            &particles.value,
            &particles.volume,
            &tree.lod_entry_values,
            &tree.lod_pos_h,
            &tree.lod_value,
            &tree.lod_volume,
            &tree.bounds,
            &f.params,
            &f.transfer,
            &f.image,
            &f.flags,
            &target.params,
            &tree.counters,
            &target.rays,
            &target.unfinished,
            &tree.lod_count,
            &target.active,
            &tree.chunk_bounds,
            &target.partial,
            &tree.entry_pos_h,
            &tree.entry_value,
            &tree.lod_range,
            &tree.lod_fill,
            &target.ray_limit,
        ];
        if first == 0 {
            // A frame starts from a clean target: nothing of an earlier frame's
            // packets (their paused state, lists, pixels) may be read again.
            ctx.cmd_fill(cmd, &target.rays, 0);
            ctx.cmd_fill(cmd, &target.partial, 0);
            ctx.cmd_fill(cmd, &target.active, 0);
            // (A segment's image already holds each ray's incoming opacity.)
            if target.segment.get().is_none() {
                ctx.cmd_fill(cmd, &target.frame.image, 0);
            }
            // Pass 0 runs only the packets whose rays may meet the particles.
            let push = [
                PACKET_RECT_ENTRY,
                target.packets[0],
                target.packets[1],
                target.stride,
            ];
            self.packet_rect.dispatch(
                cmd,
                &[&f.params, &tree.bounds, &target.unfinished],
                bytemuck::cast_slice(&push),
                [1, 1, 1],
            );
            ctx.compute_barrier(cmd);
        }
        super::record_resumable_passes(
            ctx,
            cmd,
            stage,
            &buffers,
            &target.unfinished,
            first,
            count,
            super::FirstPass::Indirect(PACKET_RECT_ENTRY as u64 * 16),
            |pass| {
                vec![
                    pass,
                    PASS_BUDGET,
                    target.packets[0],
                    target.ray_limit_per_pixel as u32,
                ]
            },
        );
    }

    /// One frame on allocated buffers: the octree build and the cast, timed.
    /// The cast runs in passes until every packet has finished (more
    /// submissions follow the first when the first's passes were not enough).
    #[allow(clippy::too_many_arguments)]
    pub fn render_frame(
        &self,
        ctx: &Context,
        particles: &GpuParticles,
        tree: &Octree,
        target: &TcTarget,
        settings: &RenderSettings,
        switches: &TcSwitches,
        lod_idle: bool,
        timer: &mut GpuTimer,
    ) -> Result<Vec<(String, f64)>> {
        self.render_frame_after(
            ctx,
            particles,
            tree,
            target,
            settings,
            switches,
            lod_idle,
            timer,
            &mut |_, _| {},
        )
    }

    /// As [`render_frame`](Self::render_frame), with `before` recorded into
    /// the same submission ahead of the build (a simulation's steps, which
    /// write `particles`; it may add its own timer marks).
    #[allow(clippy::too_many_arguments)]
    pub fn render_frame_after(
        &self,
        ctx: &Context,
        particles: &GpuParticles,
        tree: &Octree,
        target: &TcTarget,
        settings: &RenderSettings,
        switches: &TcSwitches,
        lod_idle: bool,
        timer: &mut GpuTimer,
        before: &mut dyn FnMut(vk::CommandBuffer, &mut GpuTimer),
    ) -> Result<Vec<(String, f64)>> {
        self.frame(
            ctx, particles, tree, target, settings, switches, lod_idle, timer, true, before,
        )
    }

    /// A frame: the octree build when `rebuild` (a tree built just before,
    /// as `render` has, is cast as it is), then the cast, in passes.
    #[allow(clippy::too_many_arguments)]
    fn frame(
        &self,
        ctx: &Context,
        particles: &GpuParticles,
        tree: &Octree,
        target: &TcTarget,
        settings: &RenderSettings,
        switches: &TcSwitches,
        lod_idle: bool,
        timer: &mut GpuTimer,
        rebuild: bool,
        before: &mut dyn FnMut(vk::CommandBuffer, &mut GpuTimer),
    ) -> Result<Vec<(String, f64)>> {
        // MIP is exact: no LOD, every step sampled (tolerance 0).
        let exact;
        let switches = if settings.mode == RenderMode::Mip {
            exact = TcSwitches {
                lod: false,
                tolerance: 0.0,
                ..*switches
            };
            &exact
        } else {
            switches
        };
        // Where LOD cannot engage (see `lod_cannot_engage`) the variant without it renders the same image.
        let variant = TcSwitches {
            lod: switches.lod && !lod_idle,
            ..*switches
        };
        let stage = self.variant(
            ctx,
            &variant,
            settings.mode,
            settings.kernel,
            settings.interpolant,
            settings.camera.ortho,
            tree.entry_copies,
            settings.width as u64 * settings.height as u64,
        )?;
        ctx.submit_and_wait("tc frame", |cmd| {
            self.record_frame_setup(ctx, cmd, target, settings, switches)?;
            timer.begin(cmd);
            timer.mark(cmd, "start");
            before(cmd, timer);
            if rebuild {
                self.octree.record(ctx, cmd, particles, tree, None);
                timer.mark(cmd, "build");
            }
            self.record_cast(
                ctx,
                cmd,
                particles,
                tree,
                target,
                &stage,
                0,
                PASSES_PER_SUBMIT,
            );
            timer.mark(cmd, "cast");
            Ok(())
        })?;
        let mut stages = timer.read()?;
        // The passes that ran packets: pass p + 1 runs the packets pass p
        // left, so they end after the first pass that left none.
        let mut ran = None;
        let passes = super::finish_passes(
            "the tc raycast",
            "use a larger step or a smaller image",
            PASSES_PER_SUBMIT,
            PASSES_PER_SUBMIT,
            MAX_PASSES,
            |pass| {
                // The counts of the submission's passes (the x of each
                // indirect command), in one readback; the last one's decides.
                let first = pass + 1 - PASSES_PER_SUBMIT;
                let bytes = ctx.read_buffer(
                    &target.unfinished,
                    first as u64 * 16,
                    PASSES_PER_SUBMIT as u64 * 16,
                )?;
                let left: Vec<[u32; 4]> = bytemuck::pod_collect_to_vec(&bytes);
                if ran.is_none() {
                    ran = left
                        .iter()
                        .position(|l| l[0] == 0)
                        .map(|p| first + p as u32 + 1);
                }
                Ok(left.last().map_or(0, |l| l[0]))
            },
            |first| {
                ctx.submit_and_wait("tc passes", |cmd| {
                    timer.begin(cmd);
                    timer.mark(cmd, "start");
                    self.record_cast(
                        ctx,
                        cmd,
                        particles,
                        tree,
                        target,
                        &stage,
                        first,
                        PASSES_PER_SUBMIT,
                    );
                    timer.mark(cmd, "cast");
                    Ok(())
                })?;
                super::add_stage_times(&mut stages, timer.read()?);
                Ok(())
            },
        )?;
        stages.push(("passes".into(), ran.unwrap_or(passes) as f64));
        Ok(stages)
    }

    /// Renders once: upload, octree build (sizing its buffers), cast, readback.
    ///
    /// ```no_run
    /// use topocast::render::tc::{TcRenderer, TcSwitches};
    /// # fn view() -> (topocast::ParticleSet, Vec<f32>, topocast::RenderSettings) { unimplemented!() }
    /// let (set, field, settings) = view();
    /// let ctx = topocast::Context::new()?;
    /// let tc = TcRenderer::new(&ctx)?;
    /// // The default tolerance (0.02) lets tc space samples; exact() is eq. (1) on the full lattice.
    /// let (image, report) = tc.render(&ctx, &set, &field, &settings, &TcSwitches::exact())?;
    /// println!("{:?}, approximations: {:?}", report.timings_ms, report.fallbacks);
    /// # Ok::<(), topocast::Error>(())
    /// ```
    pub fn render(
        &self,
        ctx: &Context,
        set: &ParticleSet,
        field: &[f32],
        settings: &RenderSettings,
        switches: &TcSwitches,
    ) -> Result<(Image, RenderReport)> {
        let chunks = octree::chunks_for(ctx, set.len(), octree::DEFAULT_MAX_DEPTH);
        if chunks > 1 && settings.mode == RenderMode::Dvr {
            return self.render_split(ctx, set, field, settings, switches, chunks);
        }
        self.render_part(ctx, set, field, settings, switches, None)
    }

    /// A set too large for one octree on this device
    /// ([`octree::chunks_for`]): split into k-d chunks
    /// ([`octree::split::Decomposition`]), each with its members (its
    /// particles and the ghosts that reach it) and its own octree, built and
    /// cast as a [`Segment`] one after another front to back, each starting
    /// from the opacity the chunks in front left. Exact (no LOD, every step).
    /// A chunk that still does not fit doubles the chunks, at most twice.
    fn render_split(
        &self,
        ctx: &Context,
        set: &ParticleSet,
        field: &[f32],
        settings: &RenderSettings,
        switches: &TcSwitches,
        chunks: usize,
    ) -> Result<(Image, RenderReport)> {
        settings.validate(set)?;
        settings.validate_field(set, field)?;
        let exact = TcSwitches {
            lod: false,
            tolerance: 0.0,
            ..*switches
        };
        let pixels = settings.width as usize * settings.height as usize;
        let mut chunks = chunks;
        let mut last_error = None;
        for _ in 0..3 {
            let d = octree::split::Decomposition::new(set, chunks);
            let order = d.visibility_order(&settings.camera.basis()?);
            let mut incoming = vec![0f32; pixels];
            let mut parts = Vec::with_capacity(chunks);
            let mut report = RenderReport::default();
            let (mut build, mut cast, mut largest) = (0.0, 0.0, 0usize);
            let mut failed = None;
            for &c in &order {
                let (part, part_field) = d.chunk(set, field, c);
                largest = largest.max(part.len());
                let (lo, hi) = d.domains[c];
                let segment = Segment {
                    lo,
                    hi,
                    incoming: std::mem::take(&mut incoming),
                };
                match self.render_segment(ctx, &part, &part_field, settings, &exact, &segment) {
                    Ok((image, r)) => {
                        for (name, ms) in &r.timings_ms {
                            match name.as_str() {
                                "build" => build += ms,
                                "cast" => cast += ms,
                                _ => {}
                            }
                        }
                        report.memory_bytes = report.memory_bytes.max(r.memory_bytes);
                        report.work = match (report.work, r.work) {
                            (Some(a), Some(b)) => Some(a.add(&b)),
                            (a, b) => a.or(b),
                        };
                        merge_counted(&mut report.fallbacks, r.fallbacks);
                        parts.push(image);
                    }
                    Err(e) => {
                        failed = Some(e);
                        break;
                    }
                }
                incoming = parts
                    .last()
                    .map(|p| p.pixels.iter().map(|p| p[3]).collect())
                    .unwrap_or_default();
            }
            if let Some(e) = failed {
                last_error = Some(e);
                chunks *= 2;
                continue;
            }
            let refs: Vec<&Image> = parts.iter().collect();
            let image = composite_in_order(&refs)
                .ok_or_else(|| Error::Invalid("no chunk to composite".into()))?;
            report.timings_ms = vec![("build".into(), build), ("cast".into(), cast)];
            report.fallbacks.insert(
                0,
                format!(
                    "tc: {} particles split into {chunks} k-d chunks of at most {largest} (ghosts included), each its own octree within the device's storage-buffer bindings, cast front to back as ray segments (exact: no LOD, every step)",
                    set.len()
                ),
            );
            return Ok((image, report));
        }
        Err(last_error.unwrap_or_else(|| Error::Unsupported("the split render failed".into())))
    }

    /// Renders one rank's [`Segment`] of every ray (DVR, exact switches: a
    /// tolerance's choices depend on the slabs before, which another rank
    /// casts). `set` must hold every particle whose support reaches the
    /// segment's box. The image is premultiplied: the segment's colour, and
    /// the opacity each ray leaves it with.
    pub fn render_segment(
        &self,
        ctx: &Context,
        set: &ParticleSet,
        field: &[f32],
        settings: &RenderSettings,
        switches: &TcSwitches,
        segment: &Segment,
    ) -> Result<(Image, RenderReport)> {
        if settings.mode != RenderMode::Dvr || switches.lod && switches.tolerance > 0.0 {
            return Err(Error::Unsupported(
                "a ray segment (sort-last ranks) renders dvr with exact switches (--tolerance 0 or --no-lod)".into(),
            ));
        }
        if segment.incoming.len() != settings.width as usize * settings.height as usize {
            return Err(Error::Invalid(format!(
                "segment: {} incoming opacities for a {}x{} image",
                segment.incoming.len(),
                settings.width,
                settings.height
            )));
        }
        if set.is_empty() {
            // No particle reaches the box: its rays pass through unchanged.
            let image = segment.pass_through(settings.width, settings.height);
            return Ok((image, RenderReport::default()));
        }
        self.render_part(ctx, set, field, settings, switches, Some(segment))
    }

    fn render_part(
        &self,
        ctx: &Context,
        set: &ParticleSet,
        field: &[f32],
        settings: &RenderSettings,
        switches: &TcSwitches,
        segment: Option<&Segment>,
    ) -> Result<(Image, RenderReport)> {
        settings.validate(set)?;
        settings.validate_field(set, field)?;
        let built = octree::build_for(ctx, &self.octree, set, field, octree::DEFAULT_MAX_DEPTH)?;
        let target = TcTarget::new(
            ctx,
            settings.width,
            settings.height,
            self.shape.edge,
            settings.mode,
        )?;
        if let Some(s) = segment {
            let start = s.pass_through(settings.width, settings.height);
            ctx.write_buffer(&target.frame.image, 0, bytemuck::cast_slice(&start.pixels))?;
            target.segment.set(Some((s.lo, s.hi)));
        }
        let mut timer = GpuTimer::new(ctx, 8)?;
        let leaf_edge = built.stats.root_edge / (1u32 << built.stats.depth) as f32;
        let lod_idle = lod_cannot_engage(set, settings, switches, self.shape, leaf_edge)
            || tolerance_refuses_lod(ctx, &built.tree, settings, switches)?;
        // The tree was built just now (build_for): the frame casts it as it is,
        // and reports that build's time.
        let mut stages = self.frame(
            ctx,
            &built.particles,
            &built.tree,
            &target,
            settings,
            switches,
            lod_idle,
            &mut timer,
            false,
            &mut |_, _| {},
        )?;
        let passes = super::stats::stage_ms(&stages, "passes") as u32;
        stages.retain(|(n, _)| n != "passes");
        let build_ms: f64 = built
            .timings_ms
            .iter()
            .filter(|(n, _)| n != "total")
            .map(|(_, t)| t)
            .sum();
        stages.insert(0, ("build".into(), build_ms));
        let image = super::mip_to_colour(target.frame.read_image(ctx)?, settings);
        let flags = target.frame.read_flags(ctx)?;
        let mut report = RenderReport {
            timings_ms: stages,
            memory_bytes: built.particles.bytes() + built.tree.bytes() + target.bytes(),
            work: Some(super::Work::from_flags(&flags)),
            rays_per_invocation: Some(
                self.rays_per_invocation(ctx, settings.width as u64 * settings.height as u64),
            ),
            passes: Some(passes),
            ..Default::default()
        };
        report.fallbacks = super::flag_fallbacks(&flags, settings);
        let paused = target.paused_subgroups(ctx)?;
        if paused > 0 {
            report.fallbacks.push(format!(
                "tc: {paused} subgroups paused inside a slab too large for one pass and resumed it from its partial sums (exact)"
            ));
        }
        if image.has_non_finite() {
            return Err(Error::Unsupported(
                "the tc raycaster produced non-finite pixels; please report this input".into(),
            ));
        }
        Ok((image, report))
    }
}

/// The most one step of the lattice can add to a ray's colour or opacity:
/// the transfer function's largest opacity, corrected from its reference
/// step to the step (colour is premultiplied, so no channel adds more).
/// Adaptive spacing's prior for a ray about to meet a surface (`mode.w` of
/// [`TcParams`]).
fn max_step_contribution(settings: &RenderSettings) -> f32 {
    let a = settings
        .transfer
        .points
        .iter()
        .map(|p| p[4])
        .fold(0.0f32, f32::max)
        .clamp(0.0, 1.0);
    let exponent = settings.step / settings.reference_step;
    if !(exponent.is_finite() && exponent > 0.0) {
        return 1.0;
    }
    1.0 - (1.0 - a).powf(exponent)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_adds_at_most_the_largest_opacity_at_its_length() {
        use crate::data::transfer::TransferFunction;
        let set = crate::ParticleSet {
            positions: vec![[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]],
            support: vec![0.2, 0.2],
            fields: vec![("rho".into(), vec![0.0, 1.0])],
        };
        let transfer = TransferFunction::preset("coolwarm", [0.0, 1.0]).unwrap();
        let mut settings =
            RenderSettings::for_particles(&set, set.three_quarter_view(), transfer, 64, 48);
        settings.reference_step = 0.01;
        settings.step = 0.01;
        assert!((max_step_contribution(&settings) - 0.06).abs() < 1e-6);
        // Half the reference step: 1 - (1 - 0.06)^0.5.
        settings.step = 0.005;
        let half = 1.0 - 0.94f32.sqrt();
        assert!((max_step_contribution(&settings) - half).abs() < 1e-6);
        settings.transfer = TransferFunction::preset("grey", [0.0, 1.0]).unwrap();
        assert!((max_step_contribution(&settings) - (1.0 - 0.8f32.sqrt())).abs() < 1e-6);
    }

    #[test]
    fn chunk_fallbacks_add_their_counts() {
        let mut all = vec!["tc: 87 subgroups paused (exact)".to_string()];
        merge_counted(
            &mut all,
            vec!["tc: 13 subgroups paused (exact)".into(), "rays cut".into()],
        );
        assert_eq!(all, ["tc: 100 subgroups paused (exact)", "rays cut"]);
    }

    #[test]
    fn composite_adds_colours_and_keeps_the_last_opacity() {
        let img = |c: f32, a: f32| Image {
            width: 1,
            height: 1,
            pixels: vec![[c, c, c, a]],
        };
        let front = img(0.3, 0.5);
        let back = img(0.2, 0.9);
        let out = composite_in_order(&[&front, &back]).unwrap();
        assert_eq!(out.pixels[0], [0.5, 0.5, 0.5, 0.9]);
        assert!(composite_in_order(&[]).is_none());
    }
}
