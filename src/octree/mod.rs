//! The data-parallel octree of Zhou et al., rebuilt on the GPU every frame,
//! with the paper's influence cache and level-of-detail particles
//! (sections 3, 4.3, 5, appendices A and B). Every stage is a compute shader
//! under `glsl/octree/`, recorded here into one command buffer; counts the GPU
//! computes drive the later stages through indirect dispatches and never
//! travel to the host. `cpu.rs` is the stage-by-stage CPU twin.
//!
//! Stages: bounds (reduction) -> setup (root cube, leaf depth D) -> spread
//! (each particle referenced by the up to 8 nodes of its home level that its
//! support overlaps) -> radix sort of the references by node key -> unique
//! occupied nodes -> their ancestors, sorted and unique: the internal nodes A
//! -> node array (1 + 8 |A| nodes, siblings contiguous), parents, children,
//! influence ranges -> Zhou's neighbour links, top-down -> LOD particles,
//! bottom-up -> LOD spread, sort, unique, ranges.
//!
//! Home level: the deepest level <= D whose node edge is at least the
//! particle's support diameter 2h, so that its support overlaps at most 2
//! nodes per axis there (an edge of only h would allow 3 per axis, 27 nodes).
//! D itself is the deepest level (at most `max_depth`) whose edge holds the
//! smallest support's diameter; particles with larger supports live at
//! coarser levels, and a sample gathers the references of its node and of its
//! ancestors, so no particle is ever dropped. The root cube's edge is the
//! largest extent of the supports rounded up to a power of two, which makes
//! every node edge and its inverse exact in f32 (the CPU twin agrees bit for bit).

pub mod cpu;
pub mod split;

use crate::data::particles::GpuParticles;
use crate::error::{Error, Result};
use crate::gpu::bounds::BoundsReduce;
use crate::gpu::scan::{CountSource, Scan, ScanScratch};
use crate::gpu::sort::{RadixSort, SortScratch};
use crate::gpu::types::{Bounds, OctreeNode, OctreeParams};
use crate::gpu::{Buffer, ComputeStage, Context, GpuTimer};
use ash::vk;

/// Default cap on the leaf depth D (`--max-depth`, the embedding API); the paper used 8.
pub const DEFAULT_MAX_DEPTH: u32 = 8;
/// Keys carry 3 bits per level plus a level prefix in 32 bits.
pub const MAX_SUPPORTED_DEPTH: u32 = 9;
/// No node: a missing parent, child or neighbour link (glsl/octree/common.glsl).
pub const NONE: u32 = u32::MAX;
/// Set in an influence entry's value when the node is the particle's home node
/// (the one holding its centre); the low bits are the particle index.
pub const HOME_FLAG: u32 = 0x8000_0000;
/// Influence entries per chunk of `chunk_bounds` (glsl/octree/common.glsl: CHUNK).
pub const CHUNK: u32 = 8;
/// Level of the particles' Morton keys (glsl/octree/spread.comp: ORDER_LEVEL).
pub const ORDER_LEVEL: u32 = 10;

/// Indices into the counters buffer (glsl/octree/common.glsl).
pub mod counter {
    /// Particles of the build (setup writes it).
    pub const PARTICLES: usize = 0;
    /// Influence entries (node, particle) the spread wrote, clamped to capacity.
    pub const ENTRIES: usize = 1;
    /// Occupied nodes: distinct keys among the influence entries.
    pub const OCCUPIED: usize = 2;
    /// Ancestor slots, occupied nodes times `max_depth`.
    pub const ANCESTOR_SLOTS: usize = 3;
    /// Internal nodes |A|: the distinct ancestors of the occupied nodes.
    pub const INTERNAL: usize = 4;
    /// Nodes of the node array, 1 + 8 |A|.
    pub const NODES: usize = 5;
    /// Influence entries of the LOD particles.
    pub const LOD_ENTRIES: usize = 6;
    /// Nodes with LOD influence entries.
    pub const LOD_OCCUPIED: usize = 7;
    /// The [`overflow`](super::overflow) bits of the capacities this build exceeded
    /// (0: all fit).
    pub const OVERFLOW: usize = 8;
    /// `LEVEL_BEGIN + l`: rank in A of the first internal node of level l (l < 16).
    pub const LEVEL_BEGIN: usize = 16;
    /// `RAW + c`: the unclamped value of counter c, so the host can grow to fit.
    pub const RAW: usize = 32;
    /// u32 words in the counters buffer.
    pub const COUNT: usize = 64;
}

/// Overflow bits (glsl/octree/common.glsl).
pub mod overflow {
    /// Influence entries exceeded [`Capacities::entries`](super::Capacities::entries).
    pub const ENTRIES: u32 = 1;
    /// Occupied nodes exceeded [`Capacities::occupied`](super::Capacities::occupied).
    pub const OCCUPIED: u32 = 2;
    /// Ancestor slots (occupied nodes times `max_depth`) exceeded their buffer.
    pub const ANCESTORS: u32 = 4;
    /// Internal nodes exceeded [`Capacities::internal`](super::Capacities::internal),
    /// or nodes 1 + 8 times that.
    pub const NODES: u32 = 8;
    /// LOD influence entries or LOD occupied nodes exceeded
    /// [`Capacities::lod_entries`](super::Capacities::lod_entries).
    pub const LOD_ENTRIES: u32 = 16;
    /// The tree is deeper than
    /// [`Capacities::expected_depth`](super::Capacities::expected_depth), so the
    /// sorts' key bits were too few.
    pub const DEPTH: u32 = 32;
}

/// Slots of the indirect-arguments buffer: 16 levels of neighbour passes, 16
/// of LOD merges, then one slot per data-dependent dispatch.
const ARGS_NEIGHBOURS: u64 = 0;
const ARGS_LOD: u64 = 64 * 4;
const ARGS_GENERIC: u32 = 128;
const ARGS_UINTS: u64 = 128 + 4 * 8;

/// The octree's pipelines.
pub struct OctreePipelines {
    bounds: BoundsReduce,
    setup: ComputeStage,
    spread: ComputeStage,
    publish: ComputeStage,
    unique: ComputeStage,
    ancestors: ComputeStage,
    levels: ComputeStage,
    nodes: ComputeStage,
    neighbours: ComputeStage,
    lod_merge: ComputeStage,
    lod_near: ComputeStage,
    lod_ranges: ComputeStage,
    chunk_bounds: ComputeStage,
    groups: ComputeStage,
    scan: Scan,
    sort: RadixSort,
    /// `field/sample_tree`, built on the first `sample` (a render never needs it).
    sample: std::cell::OnceCell<ComputeStage>,
}

/// How many elements each data-dependent buffer holds; grown after a build
/// whose counts did not fit (the GPU raises an overflow bit and the host
/// rebuilds), never sized for the worst case up front.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Capacities {
    /// Particles a build may be given.
    pub particles: u32,
    /// Influence entries (node, particle) of the original particles.
    pub entries: u32,
    /// Occupied nodes (nodes with influence entries); also sets the ancestor slots.
    pub occupied: u32,
    /// Internal nodes |A|, hence LOD particles; the node array holds 1 + 8 times it.
    pub internal: u32,
    /// Influence entries of the LOD particles (and LOD occupied nodes).
    pub lod_entries: u32,
    /// Deepest leaf level D the setup may choose, at most [`MAX_SUPPORTED_DEPTH`].
    pub max_depth: u32,
    /// Depth the sort passes are sized for (raised if the GPU finds a deeper tree).
    pub expected_depth: u32,
}

impl Capacities {
    /// A first guess from the particle count (4 references per particle, a
    /// node per 8 particles); the first build corrects it.
    pub fn initial(particles: u32, max_depth: u32) -> Self {
        let n = particles.max(1);
        let occupied = n.div_ceil(8).max(16);
        let internal = occupied.div_ceil(4).max(8);
        Capacities {
            particles: n,
            entries: 4 * n,
            occupied,
            internal,
            lod_entries: 8 * internal,
            max_depth,
            expected_depth: max_depth,
        }
    }

    /// Capacities that hold the counts of a finished build with 25 % to spare.
    pub fn fitted(&self, counters: &[u32], depth: u32) -> Self {
        let fit = |n: u32| n.saturating_add(n / 4).saturating_add(16);
        Capacities {
            particles: self.particles,
            entries: fit(counters[counter::ENTRIES]),
            occupied: fit(counters[counter::OCCUPIED]),
            internal: fit(counters[counter::INTERNAL]),
            lod_entries: fit(counters[counter::LOD_ENTRIES]),
            max_depth: self.max_depth,
            expected_depth: depth.max(1),
        }
    }

    /// Whether any buffer holds more than twice what the build needed.
    pub fn oversized(&self, fitted: &Capacities) -> bool {
        self.entries > 2 * fitted.entries
            || self.occupied > 2 * fitted.occupied
            || self.internal > 2 * fitted.internal
            || self.lod_entries > 2 * fitted.lod_entries
    }

    /// The largest storage buffer a build at these capacities binds (the
    /// particles' own included; entry copies, which are left out where they
    /// do not fit, excluded): its name and bytes.
    pub fn largest_buffer(&self) -> (&'static str, u64) {
        let nodes = self.nodes() as u64;
        [
            ("particles pos_h", self.particles as u64 * 16),
            ("influence keys", self.entries as u64 * 4),
            (
                "influence chunk bounds",
                2 * self.entries.div_ceil(CHUNK) as u64 * 16,
            ),
            ("ancestor keys", self.ancestor_slots() as u64 * 4),
            ("nodes", nodes * std::mem::size_of::<OctreeNode>() as u64),
            ("neighbours", nodes * 27 * 4),
            ("lod pos_h", self.internal as u64 * 16),
            ("lod influence keys", self.lod_entries as u64 * 4),
        ]
        .into_iter()
        .max_by_key(|(_, b)| *b)
        .unwrap_or(("nodes", 0))
    }

    /// The first guess held within what one binding takes (`limit` bytes):
    /// the node-sized buffers (nodes, their 27 neighbours, the LOD
    /// particles) and the ancestor slots are guessed for the worst case of a
    /// leaf per 8 particles, far above what real sets need (a random set of
    /// 10^6 has 7,121 nodes against 250,001 guessed), so they are capped; a
    /// build that needs more grows them as it grows any buffer.
    pub fn within(mut self, limit: u64) -> Self {
        let node_bytes = (27 * 4).max(std::mem::size_of::<OctreeNode>() as u64);
        let internal = ((limit / node_bytes).saturating_sub(1) / 8).min(u32::MAX as u64) as u32;
        self.internal = self.internal.min(internal.max(8));
        self.lod_entries = self.lod_entries.min(8 * self.internal);
        let occupied = (limit / 4 / self.max_depth.max(1) as u64).min(u32::MAX as u64) as u32;
        self.occupied = self.occupied.min(occupied.max(16));
        self
    }

    /// The most particles whose first build's buffers each fit `limit`
    /// bytes (the device's `maxStorageBufferRange`).
    pub fn largest_set_that_fits(limit: u64, max_depth: u32) -> u32 {
        let fits = |n: u32| {
            Capacities::initial(n, max_depth)
                .within(limit)
                .largest_buffer()
                .1
                <= limit
        };
        let (mut lo, mut hi) = (0u32, u32::MAX / 32);
        while lo < hi {
            let mid = lo + (hi - lo).div_ceil(2);
            if fits(mid) {
                lo = mid;
            } else {
                hi = mid - 1;
            }
        }
        lo
    }

    fn ancestor_slots(&self) -> u32 {
        self.occupied * self.max_depth.max(1)
    }

    fn nodes(&self) -> u32 {
        1 + 8 * self.internal
    }

    fn entry_key_bits(&self) -> u32 {
        3 * self.expected_depth + 1
    }
}

/// The octree's buffers.
pub struct Octree {
    /// What the buffers below were sized for.
    pub capacities: Capacities,
    /// The device's maxStorageBufferRange: a grown buffer stays within it where it can.
    binding_limit: u64,
    /// One [`OctreeParams`]: root cube origin and edge L, 1 / L, depth D.
    pub params: Buffer,
    /// [`counter::COUNT`] u32: the build's counts and overflow bits ([`counter`]).
    pub counters: Buffer,
    args: Buffer,
    bounds_partials: Buffer,
    /// One [`Bounds`]: the box of the particles' supports and the range of h.
    pub bounds: Buffer,
    spread_counts: Buffer,
    /// The particles' Morton keys and, once sorted, their order: spreading
    /// in that order makes every node's list spatially coherent.
    particle_keys: Buffer,
    /// Particle indices sorted by their Morton keys at [`ORDER_LEVEL`].
    pub particle_order: Buffer,
    /// Influence cache keys: level-prefixed node keys, sorted.
    pub entry_keys: Buffer,
    /// Influence cache values, with `entry_keys`: particle index, [`HOME_FLAG`] at
    /// its home node (R32UI texels).
    pub entry_values: Buffer,
    /// Per chunk of CHUNK entries, the box of its particles' supports (2 RGBA32F texels).
    pub chunk_bounds: Buffer,
    /// Per influence entry, its particle's position and support radius (RGBA32F),
    /// where `entry_copies`.
    pub entry_pos_h: Buffer,
    /// Per influence entry, its particle's value and volume (RG32F), where `entry_copies`.
    pub entry_value: Buffer,
    /// Whether the entries carry copies of their particles: where the copies
    /// would pass the device's largest storage buffer they are left out, and
    /// the cast reads a particle through its index (one fetch more).
    pub entry_copies: bool,
    /// Distinct keys of `entry_keys`: the occupied nodes, sorted.
    pub occupied_keys: Buffer,
    /// Per occupied node, the index of its first influence entry.
    pub occupied_start: Buffer,
    ancestor_keys: Buffer,
    ancestor_values: Buffer,
    /// The internal nodes A: every ancestor of an occupied node, prefixed keys sorted
    /// (so by level, then Morton order).
    pub internal_keys: Buffer,
    internal_start: Buffer,
    /// Per internal node (rank in A), its index in the node array.
    pub internal_node: Buffer,
    /// The node array: 1 + 8 |A| [`OctreeNode`], root first, siblings contiguous
    /// (two RGBA32UI texels each).
    pub nodes: Buffer,
    /// 27 node indices per node (Zhou's neighbour links, direction 13 itself), NONE
    /// where there is no node of that level.
    pub neighbours: Buffer,
    /// Per internal node, its LOD particle's mass-weighted centre and reach (RGBA32F).
    pub lod_pos_h: Buffer,
    /// Per LOD particle, the mass-weighted mean of the values beneath it (R32F).
    pub lod_value: Buffer,
    /// Per LOD particle, the total mass beneath it.
    pub lod_mass: Buffer,
    /// Per LOD particle, the total volume beneath it (R32F).
    pub lod_volume: Buffer,
    /// Originals each LOD particle stands for (its kernel weight's multiplicity).
    pub lod_count: Buffer,
    /// (min, max) of the original values beneath each LOD particle.
    pub lod_range: Buffer,
    /// Per internal node, (fill, near fill): the share of its volume in leaves
    /// home to particles, and the least of that over it and its neighbours
    /// (cpu::LodParticle::fill and near_fill; RG32F).
    pub lod_fill: Buffer,
    lod_counts: Buffer,
    /// LOD influence cache keys: each LOD particle spread at its node's level, sorted.
    pub lod_entry_keys: Buffer,
    /// LOD influence cache values: LOD particle index (rank in A), [`HOME_FLAG`] at
    /// its home node (R32UI texels).
    pub lod_entry_values: Buffer,
    lod_occupied_keys: Buffer,
    lod_occupied_start: Buffer,
    scan_scratch: ScanScratch,
    sort_scratch: SortScratch,
}

/// What a build produced, read back from the counters (a few hundred bytes).
#[derive(Clone, Debug, serde::Serialize)]
pub struct OctreeStats {
    /// Leaf depth D the setup chose.
    pub depth: u32,
    /// Nodes of each level 0..=D (the root level holds 1).
    pub nodes_per_level: Vec<u32>,
    /// Nodes in the node array, 1 + 8 |A|.
    pub nodes: u32,
    /// Nodes without children: all nodes but the internal ones.
    pub leaf_nodes: u32,
    /// Nodes referenced by at least one influence entry.
    pub occupied_nodes: u32,
    /// Influence entries (node, particle) of the original particles.
    pub influence_entries: u32,
    /// LOD particles, one per internal node.
    pub lod_particles: u32,
    /// Influence entries of the LOD particles.
    pub lod_entries: u32,
    /// Device memory the tree's buffers take ([`Octree::bytes`]).
    pub memory_bytes: u64,
    /// Builds it took (more than one when a buffer had to grow).
    pub attempts: u32,
    /// Edge L of the root cube in the particles' units, a power of two.
    pub root_edge: f32,
}

impl Octree {
    /// Allocates every buffer at `capacities`; the texel-read ones get their formats.
    /// Entry copies are left out where they would pass `maxStorageBufferRange`.
    pub fn new(ctx: &Context, capacities: Capacities) -> Result<Self> {
        // The buffers the cast reads as uniform texel buffers get their formats.
        const U32: vk::Format = vk::Format::R32_UINT;
        const F32: vk::Format = vk::Format::R32_SFLOAT;
        let c = capacities;
        let b = |name: &str, elems: u64, bytes: u64| {
            ctx.storage_buffer(&format!("octree {name}"), elems.max(1) * bytes)
        };
        let slots = c.ancestor_slots() as u64;
        let nodes = c.nodes() as u64;
        let entry_copies =
            c.entries.max(1) as u64 * 16 <= ctx.info().max_storage_buffer_range as u64;
        let copies = if entry_copies { c.entries as u64 } else { 1 };
        let biggest = [
            c.entries,
            c.ancestor_slots(),
            c.lod_entries,
            c.particles,
            c.internal,
        ]
        .into_iter()
        .max()
        .unwrap_or(1);
        Ok(Octree {
            capacities,
            binding_limit: ctx.info().max_storage_buffer_range as u64,
            params: b("params", 1, std::mem::size_of::<OctreeParams>() as u64)?,
            counters: b("counters", counter::COUNT as u64, 4)?,
            args: b("indirect args", ARGS_UINTS, 4)?,
            bounds_partials: b(
                "bounds partials",
                BoundsReduce::partial_count(c.particles) as u64,
                std::mem::size_of::<Bounds>() as u64,
            )?,
            bounds: b("bounds", 1, std::mem::size_of::<Bounds>() as u64)?,
            spread_counts: b("spread counts", c.particles as u64, 4)?,
            particle_keys: b("particle morton keys", c.particles as u64, 4)?,
            particle_order: b("particle morton order", c.particles as u64, 4)?,
            entry_keys: b("influence keys", c.entries as u64, 4)?,
            entry_values: b("influence values", c.entries as u64, 4)?.with_texel_format(U32)?,
            chunk_bounds: b(
                "influence chunk bounds",
                2 * c.entries.div_ceil(CHUNK) as u64,
                16,
            )?
            .with_texel_format(vk::Format::R32G32B32A32_SFLOAT)?,
            entry_pos_h: b("influence particles pos_h", copies, 16)?
                .with_texel_format(vk::Format::R32G32B32A32_SFLOAT)?,
            entry_value: b("influence particles value", copies, 8)?
                .with_texel_format(vk::Format::R32G32_SFLOAT)?,
            entry_copies,
            occupied_keys: b("occupied keys", c.occupied as u64, 4)?,
            occupied_start: b("occupied start", c.occupied as u64, 4)?,
            ancestor_keys: b("ancestor keys", slots, 4)?,
            ancestor_values: b("ancestor values", slots, 4)?,
            internal_keys: b("internal keys", c.internal as u64, 4)?,
            internal_start: b("internal start", c.internal as u64, 4)?,
            internal_node: b("internal node index", c.internal as u64, 4)?,
            // Two RGBA32UI texels per node, as the cast reads them.
            nodes: b("nodes", nodes, std::mem::size_of::<OctreeNode>() as u64)?
                .with_texel_format(vk::Format::R32G32B32A32_UINT)?,
            neighbours: b("neighbours", nodes * 27, 4)?.with_texel_format(U32)?,
            lod_pos_h: b("lod pos_h", c.internal as u64, 16)?
                .with_texel_format(vk::Format::R32G32B32A32_SFLOAT)?,
            lod_value: b("lod value", c.internal as u64, 4)?.with_texel_format(F32)?,
            lod_mass: b("lod mass", c.internal as u64, 4)?,
            lod_volume: b("lod volume", c.internal as u64, 4)?.with_texel_format(F32)?,
            lod_count: b("lod multiplicity", c.internal as u64, 4)?.with_texel_format(F32)?,
            lod_range: b("lod value range", c.internal as u64, 8)?
                .with_texel_format(vk::Format::R32G32_SFLOAT)?,
            lod_fill: b("lod fill", c.internal as u64, 8)?
                .with_texel_format(vk::Format::R32G32_SFLOAT)?,
            lod_counts: b("lod spread counts", c.internal as u64, 4)?,
            lod_entry_keys: b("lod influence keys", c.lod_entries as u64, 4)?,
            lod_entry_values: b("lod influence values", c.lod_entries as u64, 4)?
                .with_texel_format(U32)?,
            lod_occupied_keys: b("lod occupied keys", c.lod_entries as u64, 4)?,
            lod_occupied_start: b("lod occupied start", c.lod_entries as u64, 4)?,
            scan_scratch: ScanScratch::new(ctx, "octree", biggest)?,
            sort_scratch: SortScratch::new(
                ctx,
                "octree",
                [c.entries, c.ancestor_slots(), c.lod_entries, c.particles]
                    .into_iter()
                    .max()
                    .unwrap_or(1),
            )?,
        })
    }

    /// Device memory all of the tree's buffers and scratch take, in bytes.
    pub fn bytes(&self) -> u64 {
        [
            &self.params,
            &self.counters,
            &self.args,
            &self.bounds_partials,
            &self.bounds,
            &self.spread_counts,
            &self.particle_keys,
            &self.particle_order,
            &self.entry_keys,
            &self.entry_values,
            &self.chunk_bounds,
            &self.entry_pos_h,
            &self.entry_value,
            &self.occupied_keys,
            &self.occupied_start,
            &self.ancestor_keys,
            &self.ancestor_values,
            &self.internal_keys,
            &self.internal_start,
            &self.internal_node,
            &self.nodes,
            &self.neighbours,
            &self.lod_pos_h,
            &self.lod_value,
            &self.lod_mass,
            &self.lod_volume,
            &self.lod_count,
            &self.lod_range,
            &self.lod_fill,
            &self.lod_counts,
            &self.lod_entry_keys,
            &self.lod_entry_values,
            &self.lod_occupied_keys,
            &self.lod_occupied_start,
        ]
        .iter()
        .map(|b| b.size())
        .sum::<u64>()
            + self.scan_scratch.bytes()
            + self.sort_scratch.bytes()
    }

    /// Reads the [`counter::COUNT`] counters of the last build back to the host.
    pub fn read_counters(&self, ctx: &Context) -> Result<Vec<u32>> {
        ctx.read_pod::<u32>(&self.counters, counter::COUNT)
    }

    /// Reads the last build's [`OctreeParams`] back to the host.
    pub fn read_params(&self, ctx: &Context) -> Result<OctreeParams> {
        Ok(ctx.read_pod::<OctreeParams>(&self.params, 1)?[0])
    }

    /// After a build has completed: when a count did not fit its buffer,
    /// replaces the tree by one with grown buffers (to be built again) and
    /// returns true.
    pub fn grow_if_overflowed(&mut self, ctx: &Context) -> Result<bool> {
        let counters = self.read_counters(ctx)?;
        if counters[counter::OVERFLOW] == 0 {
            return Ok(false);
        }
        let depth = self.read_params(ctx)?.depth[0];
        *self = Octree::new(ctx, self.grown(&counters, depth))?;
        Ok(true)
    }

    /// Capacities that fit the counts of a build that overflowed (the GPU's counters).
    pub fn grown(&self, counters: &[u32], depth: u32) -> Capacities {
        let mut c = self.capacities;
        let bits = counters[counter::OVERFLOW];
        let fit =
            |raw: u32, cap: u32| -> u32 { cap.max(raw.saturating_add(raw / 4).saturating_add(16)) };
        if bits & overflow::ENTRIES != 0 {
            // The 25 % to spare only as far as one binding holds (influence
            // keys and chunk bounds take 4 bytes per entry).
            let raw = counters[counter::RAW + counter::ENTRIES];
            let room = (self.binding_limit / 4).min(u32::MAX as u64) as u32;
            c.entries = fit(raw, c.entries);
            if raw <= room {
                c.entries = c.entries.min(room.max(self.capacities.entries));
            }
        }
        if bits & overflow::OCCUPIED != 0 {
            c.occupied = fit(counters[counter::RAW + counter::OCCUPIED], c.occupied);
        }
        if bits & overflow::ANCESTORS != 0 {
            // Slots are occupied * depth; the occupied capacity sets them.
            c.occupied = fit(
                counters[counter::RAW + counter::ANCESTOR_SLOTS] / c.max_depth.max(1) + 1,
                c.occupied,
            );
        }
        if bits & overflow::NODES != 0 || counters[counter::RAW + counter::INTERNAL] > c.internal {
            c.internal = fit(
                counters[counter::RAW + counter::INTERNAL]
                    .max(counters[counter::RAW + counter::NODES] / 8 + 1),
                c.internal,
            );
        }
        if bits & overflow::LOD_ENTRIES != 0 {
            c.lod_entries = fit(counters[counter::RAW + counter::LOD_ENTRIES], c.lod_entries);
        }
        if bits & overflow::DEPTH != 0 {
            c.expected_depth = depth.max(c.expected_depth);
        }
        c
    }
}

fn push<T: bytemuck::Pod>(v: &T) -> &[u8] {
    bytemuck::bytes_of(v)
}

impl OctreePipelines {
    /// Creates every build pipeline on `ctx` (the sample pipeline waits for its first use).
    pub fn new(ctx: &Context) -> Result<Self> {
        let s = |name: &str| ComputeStage::new(ctx, name, &[]);
        Ok(OctreePipelines {
            bounds: BoundsReduce::new(ctx)?,
            setup: s("octree/setup")?,
            spread: s("octree/spread")?,
            publish: s("octree/publish")?,
            unique: s("octree/unique")?,
            ancestors: s("octree/ancestors")?,
            levels: s("octree/levels")?,
            nodes: s("octree/nodes")?,
            neighbours: s("octree/neighbours")?,
            lod_merge: s("octree/lod_merge")?,
            lod_near: s("octree/lod_near")?,
            lod_ranges: s("octree/lod_ranges")?,
            chunk_bounds: s("octree/chunk_bounds")?,
            groups: s("indirect/groups")?,
            scan: Scan::new(ctx)?,
            sort: RadixSort::new(ctx)?,
            sample: std::cell::OnceCell::new(),
        })
    }

    /// Records `groups` args for a count in the counters block; returns the args byte offset.
    fn record_groups(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        tree: &Octree,
        slot: u32,
        counter: usize,
        per_group: u32,
    ) -> u64 {
        let args_index = ARGS_GENERIC + 4 * slot;
        self.groups.dispatch(
            cmd,
            &[&tree.counters, &tree.args],
            push(&[counter as u32, per_group, args_index, u32::MAX]),
            [1, 1, 1],
        );
        ctx.compute_barrier(cmd);
        args_index as u64 * 4
    }

    /// Publishes a scan's grand total (or a counter times `multiplier`) as counter `target`.
    #[allow(clippy::too_many_arguments)]
    fn record_publish(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        tree: &Octree,
        source: &Buffer,
        source_index: u32,
        target: usize,
        multiplier: u32,
        capacity: u32,
        bit: u32,
    ) {
        self.publish.dispatch(
            cmd,
            &[source, &tree.counters],
            push(&[source_index, target as u32, multiplier, capacity, bit]),
            [1, 1, 1],
        );
        ctx.compute_barrier(cmd);
    }

    /// Unique keys of a sorted array of `count_counter` keys, into `keys`/`starts`; count into `target`.
    #[allow(clippy::too_many_arguments)]
    fn record_unique(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        tree: &Octree,
        sorted: &Buffer,
        count_counter: usize,
        keys: &Buffer,
        starts: &Buffer,
        target: usize,
        capacity: u32,
        bit: u32,
        slot: u32,
    ) {
        let args = self.record_groups(ctx, cmd, tree, slot, count_counter, 256);
        // The flags live in the sort's ping-pong keys: every unique pass
        // consumes its flags before the next sort runs.
        let flags = tree.sort_scratch.spare_keys();
        let bufs = [sorted, flags, keys, starts, &tree.counters];
        self.unique.dispatch_indirect(
            cmd,
            &bufs,
            push(&[0u32, count_counter as u32, capacity]),
            &tree.args,
            args,
        );
        ctx.compute_barrier(cmd);
        self.scan.record(
            ctx,
            cmd,
            flags,
            CountSource {
                buffer: &tree.counters,
                index: count_counter as u32,
            },
            &tree.scan_scratch,
        );
        self.record_publish(
            ctx,
            cmd,
            tree,
            &tree.scan_scratch.control,
            0,
            target,
            1,
            capacity,
            bit,
        );
        self.unique.dispatch_indirect(
            cmd,
            &bufs,
            push(&[1u32, count_counter as u32, capacity]),
            &tree.args,
            args,
        );
        ctx.compute_barrier(cmd);
    }

    /// Records the whole build for `particles` into `cmd`, with timestamps
    /// between stages when `timer` is given.
    pub fn record(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        particles: &GpuParticles,
        tree: &Octree,
        mut timer: Option<&mut GpuTimer>,
    ) {
        let c = tree.capacities;
        let n = particles.count;
        assert!(
            n <= c.particles,
            "octree sized for {} particles, given {n}",
            c.particles
        );
        let mut mark = |cmd, label: &str| {
            if let Some(t) = timer.as_deref_mut() {
                t.mark(cmd, label)
            }
        };
        ctx.cmd_fill(cmd, &tree.counters, 0);
        ctx.compute_barrier(cmd);
        self.bounds.record(
            ctx,
            cmd,
            &particles.pos_h,
            n,
            &tree.bounds_partials,
            &tree.bounds,
        );
        self.setup.dispatch(
            cmd,
            &[&tree.bounds, &tree.params, &tree.counters],
            push(&[c.max_depth, c.expected_depth, n]),
            [1, 1, 1],
        );
        ctx.compute_barrier(cmd);
        mark(cmd, "bounds");

        // The particles in Morton order: their keys, sorted with their indices.
        let groups = [n.div_ceil(256), 1, 1];
        self.spread.dispatch(
            cmd,
            &[
                &tree.params,
                &particles.pos_h,
                &tree.spread_counts,
                &tree.particle_keys,
                &tree.particle_order,
                &tree.counters,
                &tree.internal_keys,
                &tree.particle_order,
            ],
            push(&[2u32, 0, c.particles, counter::PARTICLES as u32, 0]),
            groups,
        );
        ctx.compute_barrier(cmd);
        self.sort.record(
            ctx,
            cmd,
            &tree.particle_keys,
            &tree.particle_order,
            CountSource {
                buffer: &tree.counters,
                index: counter::PARTICLES as u32,
            },
            3 * ORDER_LEVEL,
            &tree.sort_scratch,
        );
        mark(cmd, "order");

        // Spread the original particles in that order (count, scan, write).
        let spread_bufs = [
            &tree.params,
            &particles.pos_h,
            &tree.spread_counts,
            &tree.entry_keys,
            &tree.entry_values,
            &tree.counters,
            &tree.internal_keys,
            &tree.particle_order,
        ];
        self.spread.dispatch(
            cmd,
            &spread_bufs,
            push(&[0u32, 0, c.entries, counter::PARTICLES as u32, 1]),
            groups,
        );
        ctx.compute_barrier(cmd);
        self.scan.record(
            ctx,
            cmd,
            &tree.spread_counts,
            CountSource {
                buffer: &tree.counters,
                index: counter::PARTICLES as u32,
            },
            &tree.scan_scratch,
        );
        self.record_publish(
            ctx,
            cmd,
            tree,
            &tree.scan_scratch.control,
            0,
            counter::ENTRIES,
            1,
            c.entries,
            overflow::ENTRIES,
        );
        self.spread.dispatch(
            cmd,
            &spread_bufs,
            push(&[1u32, 0, c.entries, counter::PARTICLES as u32, 1]),
            groups,
        );
        ctx.compute_barrier(cmd);
        mark(cmd, "spread");

        self.sort.record(
            ctx,
            cmd,
            &tree.entry_keys,
            &tree.entry_values,
            CountSource {
                buffer: &tree.counters,
                index: counter::ENTRIES as u32,
            },
            c.entry_key_bits(),
            &tree.sort_scratch,
        );
        mark(cmd, "sort");

        self.record_unique(
            ctx,
            cmd,
            tree,
            &tree.entry_keys,
            counter::ENTRIES,
            &tree.occupied_keys,
            &tree.occupied_start,
            counter::OCCUPIED,
            c.occupied,
            overflow::OCCUPIED,
            0,
        );
        mark(cmd, "unique");

        // The chunks' bounds and the entries' particles, over the sorted entries.
        let args = self.record_groups(ctx, cmd, tree, 7, counter::ENTRIES, 64 * CHUNK);
        self.chunk_bounds.dispatch_indirect(
            cmd,
            &[
                &tree.counters,
                &tree.entry_values,
                &particles.pos_h,
                &tree.chunk_bounds,
                &particles.value,
                &particles.volume,
                &tree.entry_pos_h,
                &tree.entry_value,
            ],
            push(&[c.entries, tree.entry_copies as u32]),
            &tree.args,
            args,
        );
        ctx.compute_barrier(cmd);
        mark(cmd, "chunks");

        // Internal nodes: every ancestor of an occupied node, sorted and unique.
        let args = self.record_groups(ctx, cmd, tree, 1, counter::OCCUPIED, 256);
        self.ancestors.dispatch_indirect(
            cmd,
            &[
                &tree.occupied_keys,
                &tree.ancestor_keys,
                &tree.ancestor_values,
                &tree.counters,
            ],
            push(&[c.max_depth, c.ancestor_slots()]),
            &tree.args,
            args,
        );
        ctx.compute_barrier(cmd);
        self.record_publish(
            ctx,
            cmd,
            tree,
            &tree.counters,
            counter::OCCUPIED as u32,
            counter::ANCESTOR_SLOTS,
            c.max_depth,
            c.ancestor_slots(),
            overflow::ANCESTORS,
        );
        self.sort.record(
            ctx,
            cmd,
            &tree.ancestor_keys,
            &tree.ancestor_values,
            CountSource {
                buffer: &tree.counters,
                index: counter::ANCESTOR_SLOTS as u32,
            },
            c.entry_key_bits(),
            &tree.sort_scratch,
        );
        self.record_unique(
            ctx,
            cmd,
            tree,
            &tree.ancestor_keys,
            counter::ANCESTOR_SLOTS,
            &tree.internal_keys,
            &tree.internal_start,
            counter::INTERNAL,
            c.internal,
            overflow::NODES,
            2,
        );
        self.levels.dispatch(
            cmd,
            &[&tree.internal_keys, &tree.counters, &tree.args],
            push(&c.nodes()),
            [1, 1, 1],
        );
        ctx.compute_barrier(cmd);

        // Node array, then neighbours top-down.
        let node_bufs = [
            &tree.internal_keys,
            &tree.internal_node,
            &tree.occupied_keys,
            &tree.occupied_start,
            &tree.nodes,
            &tree.neighbours,
            &tree.counters,
        ];
        let args = self.record_groups(ctx, cmd, tree, 3, counter::INTERNAL, 64);
        self.nodes
            .dispatch_indirect(cmd, &node_bufs, push(&0u32), &tree.args, args);
        ctx.compute_barrier(cmd);
        let node_args = self.record_groups(ctx, cmd, tree, 4, counter::NODES, 64);
        self.nodes
            .dispatch_indirect(cmd, &node_bufs, push(&1u32), &tree.args, node_args);
        ctx.compute_barrier(cmd);
        for level in 1..=c.max_depth {
            self.neighbours.dispatch_indirect(
                cmd,
                &[&tree.nodes, &tree.neighbours, &tree.counters],
                push(&level),
                &tree.args,
                ARGS_NEIGHBOURS + 16 * level as u64,
            );
            ctx.compute_barrier(cmd);
        }
        mark(cmd, "nodes");

        // Level-of-detail particles, bottom-up, then their own influence cache.
        for level in (0..c.max_depth).rev() {
            self.lod_merge.dispatch_indirect(
                cmd,
                &[
                    &tree.params,
                    &tree.nodes,
                    &tree.internal_node,
                    &tree.entry_values,
                    &particles.pos_h,
                    &particles.value,
                    &particles.mass,
                    &particles.volume,
                    &tree.lod_pos_h,
                    &tree.lod_value,
                    &tree.lod_mass,
                    &tree.lod_volume,
                    &tree.counters,
                    &tree.lod_count,
                    &tree.lod_range,
                    &tree.lod_fill,
                ],
                push(&level),
                &tree.args,
                ARGS_LOD + 16 * level as u64,
            );
            ctx.compute_barrier(cmd);
        }
        // (Slot 3 again: the node array's first pass, long done, had it.)
        let args = self.record_groups(ctx, cmd, tree, 3, counter::INTERNAL, 64);
        self.lod_near.dispatch_indirect(
            cmd,
            &[
                &tree.nodes,
                &tree.neighbours,
                &tree.internal_node,
                &tree.entry_values,
                &tree.lod_fill,
                &tree.counters,
            ],
            &[],
            &tree.args,
            args,
        );
        ctx.compute_barrier(cmd);
        let lod_spread_bufs = [
            &tree.params,
            &tree.lod_pos_h,
            &tree.lod_counts,
            &tree.lod_entry_keys,
            &tree.lod_entry_values,
            &tree.counters,
            &tree.internal_keys,
            &tree.particle_order,
        ];
        let args = self.record_groups(ctx, cmd, tree, 5, counter::INTERNAL, 256);
        self.spread.dispatch_indirect(
            cmd,
            &lod_spread_bufs,
            push(&[0u32, 1, c.lod_entries, counter::INTERNAL as u32, 0]),
            &tree.args,
            args,
        );
        ctx.compute_barrier(cmd);
        self.scan.record(
            ctx,
            cmd,
            &tree.lod_counts,
            CountSource {
                buffer: &tree.counters,
                index: counter::INTERNAL as u32,
            },
            &tree.scan_scratch,
        );
        self.record_publish(
            ctx,
            cmd,
            tree,
            &tree.scan_scratch.control,
            0,
            counter::LOD_ENTRIES,
            1,
            c.lod_entries,
            overflow::LOD_ENTRIES,
        );
        self.spread.dispatch_indirect(
            cmd,
            &lod_spread_bufs,
            push(&[1u32, 1, c.lod_entries, counter::INTERNAL as u32, 0]),
            &tree.args,
            args,
        );
        ctx.compute_barrier(cmd);
        self.sort.record(
            ctx,
            cmd,
            &tree.lod_entry_keys,
            &tree.lod_entry_values,
            CountSource {
                buffer: &tree.counters,
                index: counter::LOD_ENTRIES as u32,
            },
            c.entry_key_bits(),
            &tree.sort_scratch,
        );
        self.record_unique(
            ctx,
            cmd,
            tree,
            &tree.lod_entry_keys,
            counter::LOD_ENTRIES,
            &tree.lod_occupied_keys,
            &tree.lod_occupied_start,
            counter::LOD_OCCUPIED,
            c.lod_entries,
            overflow::LOD_ENTRIES,
            6,
        );
        self.lod_ranges.dispatch_indirect(
            cmd,
            &[
                &tree.nodes,
                &tree.lod_occupied_keys,
                &tree.lod_occupied_start,
                &tree.counters,
            ],
            &[],
            &tree.args,
            node_args,
        );
        ctx.compute_barrier(cmd);
        mark(cmd, "lod");
    }

    /// Builds the tree for `particles`, growing the buffers and rebuilding
    /// when a count did not fit. `tree` is replaced when it grows.
    pub fn build(
        &self,
        ctx: &Context,
        particles: &GpuParticles,
        tree: &mut Octree,
        timer: &mut GpuTimer,
    ) -> Result<OctreeStats> {
        for attempt in 1..=6 {
            ctx.submit_and_wait("octree build", |cmd| {
                timer.begin(cmd);
                timer.mark(cmd, "start");
                self.record(ctx, cmd, particles, tree, Some(timer));
                Ok(())
            })?;
            let counters = tree.read_counters(ctx)?;
            let params = tree.read_params(ctx)?;
            if counters[counter::OVERFLOW] == 0 {
                let stats = stats_from(&counters, &params, tree, attempt);
                // Later builds sort only the key bits this depth needs.
                tree.capacities.expected_depth = params.depth[0].max(1);
                return Ok(stats);
            }
            let grown = tree.grown(&counters, params.depth[0]);
            *tree = Octree::new(ctx, grown)?;
        }
        Err(Error::Unsupported(
            "the octree kept outgrowing its buffers after 6 builds; please report this input"
                .into(),
        ))
    }
}

fn stats_from(
    counters: &[u32],
    params: &OctreeParams,
    tree: &Octree,
    attempts: u32,
) -> OctreeStats {
    let depth = params.depth[0];
    let begin = |l: usize| counters[counter::LEVEL_BEGIN + l];
    let mut nodes_per_level = vec![1u32];
    for l in 1..=depth as usize {
        nodes_per_level.push(8 * (begin(l) - begin(l - 1)));
    }
    let internal = counters[counter::INTERNAL];
    OctreeStats {
        depth,
        nodes: counters[counter::NODES],
        leaf_nodes: counters[counter::NODES] - internal,
        nodes_per_level,
        occupied_nodes: counters[counter::OCCUPIED],
        influence_entries: counters[counter::ENTRIES],
        lod_particles: internal,
        lod_entries: counters[counter::LOD_ENTRIES],
        memory_bytes: tree.bytes(),
        attempts,
        root_edge: params.origin_edge[3],
    }
}

impl OctreePipelines {
    /// The radix sort's digit size and workgroup on this device.
    pub fn sort_shape(&self) -> crate::gpu::sort::SortShape {
        self.sort.shape()
    }

    /// `runs` timed rebuilds of a built tree on its right-sized buffers, as
    /// every frame of a simulation would rebuild it: each run's stage timings.
    pub fn timed_rebuilds(
        &self,
        ctx: &Context,
        built: &mut BuiltOctree,
        runs: usize,
    ) -> Result<Vec<Vec<(String, f64)>>> {
        let mut timer = GpuTimer::new(ctx, 16)?;
        let mut out = Vec::new();
        for _ in 0..runs.max(1) {
            built.stats = self.build(ctx, &built.particles, &mut built.tree, &mut timer)?;
            out.push(timer.read()?);
        }
        Ok(out)
    }

    /// Eq. (1) at `points` through a built tree, at full detail (no LOD):
    /// (numerator, denominator) per point.
    #[allow(clippy::too_many_arguments)]
    pub fn sample(
        &self,
        ctx: &Context,
        particles: &GpuParticles,
        tree: &Octree,
        points: &[[f32; 3]],
        kernel: crate::Kernel,
        interpolant: crate::Interpolant,
    ) -> Result<Vec<[f32; 2]>> {
        self.sample_timed(ctx, particles, tree, points, kernel, interpolant, None)
    }

    /// As [`sample`](Self::sample), with a timer mark `query` after the dispatch.
    #[allow(clippy::too_many_arguments)]
    pub fn sample_timed(
        &self,
        ctx: &Context,
        particles: &GpuParticles,
        tree: &Octree,
        points: &[[f32; 3]],
        kernel: crate::Kernel,
        interpolant: crate::Interpolant,
        mut timer: Option<&mut GpuTimer>,
    ) -> Result<Vec<[f32; 2]>> {
        let pts: Vec<[f32; 4]> = points.iter().map(|p| [p[0], p[1], p[2], 0.0]).collect();
        let points_buf = ctx.upload_buffer("tree sample points", bytemuck::cast_slice(&pts))?;
        let out = ctx.storage_buffer("tree sample results", points.len() as u64 * 8)?;
        let n = points.len() as u32;
        if self.sample.get().is_none() {
            let _ = self
                .sample
                .set(ComputeStage::new(ctx, "field/sample_tree", &[])?);
        }
        let sample = self.sample.get().expect("set above");
        ctx.submit_and_wait("tree sample", |cmd| {
            if let Some(t) = timer.as_deref_mut() {
                t.begin(cmd);
                t.mark(cmd, "start");
            }
            sample.dispatch(
                cmd,
                &[
                    &tree.params,
                    &tree.nodes,
                    &tree.entry_values,
                    &particles.pos_h,
                    &particles.value,
                    &particles.volume,
                    &points_buf,
                    &out,
                    &tree.counters,
                ],
                push(&[n, kernel.gpu_id(), interpolant.gpu_id()]),
                [n.div_ceil(64), 1, 1],
            );
            if let Some(t) = timer {
                t.mark(cmd, "query");
            }
            Ok(())
        })?;
        ctx.read_pod::<[f32; 2]>(&out, n as usize)
    }
}

/// Runs the node-cache walk and descent of `glsl/octree/key_stack.glsl` (the
/// shuffled-key stack of appendix A, built by subgroup prefix sums) through a
/// built tree, for each query (point, target level, start node): the node
/// the walk from the start reaches, the node the descent from the root
/// reaches, the stack's key at the target level, and the walk's steps. The
/// twins are `cpu::walk`, `cpu::descend` and `cpu::shuffled_key`.
pub fn key_walk(
    ctx: &Context,
    tree: &Octree,
    queries: &[([f32; 3], u32, u32)],
) -> Result<Vec<[u32; 4]>> {
    if queries.is_empty() {
        return Ok(Vec::new());
    }
    let stage = ComputeStage::new(ctx, "octree/key_walk", &[])?;
    let packed: Vec<[u32; 4]> = queries
        .iter()
        .map(|(x, target, start)| {
            [
                x[0].to_bits(),
                x[1].to_bits(),
                x[2].to_bits(),
                (target & 0xFF) | (start << 8),
            ]
        })
        .collect();
    let input = ctx.upload_buffer("key walk queries", bytemuck::cast_slice(&packed))?;
    let out = ctx.storage_buffer("key walk results", queries.len() as u64 * 16)?;
    let n = queries.len() as u32;
    ctx.submit_and_wait("key walk", |cmd| {
        stage.dispatch(
            cmd,
            &[&tree.params, &tree.nodes, &tree.neighbours, &input, &out],
            push(&[n]),
            [n, 1, 1],
        );
        Ok(())
    })?;
    ctx.read_pod::<[u32; 4]>(&out, queries.len())
}

/// Uploads, builds and keeps everything a tree query needs.
pub struct BuiltOctree {
    /// The uploaded particles the tree was built from.
    pub particles: GpuParticles,
    /// The built tree, on right-sized buffers.
    pub tree: Octree,
    /// What the (last) build produced.
    pub stats: OctreeStats,
    /// (stage, milliseconds) of the last build, as [`GpuTimer::read`] gives them.
    pub timings_ms: Vec<(String, f64)>,
}

/// Whether `n` particles pass [`build_for`]'s up-front check on `ctx`: each
/// buffer of the first build within one storage-buffer binding.
pub fn fits_one_tree(ctx: &Context, n: usize, max_depth: u32) -> bool {
    let limit = ctx.info().max_storage_buffer_range as u64;
    let capacities = Capacities::initial(n.min(u32::MAX as usize) as u32, max_depth).within(limit);
    capacities.largest_buffer().1 <= limit && n <= u32::MAX as usize / 32
}

/// How many k-d chunks ([`split::Decomposition`]) a set of `n` particles
/// is cast in, each with its own octree: 1 where one tree holds it, else
/// enough that each chunk has at most half the largest set one tree holds
/// (room for ghosts and for more than 4 references a particle).
pub fn chunks_for(ctx: &Context, n: usize, max_depth: u32) -> usize {
    if fits_one_tree(ctx, n, max_depth) {
        return 1;
    }
    let limit = ctx.info().max_storage_buffer_range as u64;
    let per_chunk = (Capacities::largest_set_that_fits(limit, max_depth) / 2).max(1) as usize;
    n.div_ceil(per_chunk).max(2)
}

/// Uploads `set` (rendering `field`) and builds its octree once.
///
/// ```no_run
/// use topocast::octree::{build_for, OctreePipelines, DEFAULT_MAX_DEPTH};
/// # fn particles() -> (topocast::ParticleSet, Vec<f32>) { unimplemented!() }
/// let (set, field) = particles();
/// let ctx = topocast::Context::new()?;
/// let built = build_for(&ctx, &OctreePipelines::new(&ctx)?, &set, &field, DEFAULT_MAX_DEPTH)?;
/// println!("depth {}, stages {:?}", built.stats.depth, built.timings_ms);
/// # Ok::<(), topocast::Error>(())
/// ```
pub fn build_for(
    ctx: &Context,
    pipelines: &OctreePipelines,
    set: &crate::ParticleSet,
    field: &[f32],
    max_depth: u32,
) -> Result<BuiltOctree> {
    if max_depth > MAX_SUPPORTED_DEPTH {
        return Err(Error::Invalid(format!("--max-depth {max_depth}: at most {MAX_SUPPORTED_DEPTH} levels fit the 32-bit shuffled keys")));
    }
    set.validate()?;
    // A set too large for one binding of some buffer is refused up front,
    // with what would fit (rather than by whichever allocation fails first).
    let limit = ctx.info().max_storage_buffer_range as u64;
    let capacities =
        Capacities::initial(set.len().min(u32::MAX as usize) as u32, max_depth).within(limit);
    let (buffer, bytes) = capacities.largest_buffer();
    if bytes > limit || set.len() > u32::MAX as usize / 32 {
        return Err(Error::Unsupported(format!(
            "{} particles do not fit tc's octree on this device: its {buffer} buffer would take {bytes} bytes, and the device binds at most {limit} bytes per storage buffer (maxStorageBufferRange); the largest set that fits has at most {} particles, fewer where each particle reaches more than 4 nodes (basic and the reference are not bound by it)",
            set.len(),
            Capacities::largest_set_that_fits(limit, max_depth)
        )));
    }
    let particles = GpuParticles::upload(ctx, set, field)?;
    let mut tree = Octree::new(ctx, capacities)?;
    let mut timer = GpuTimer::new(ctx, 16)?;
    let mut stats = pipelines.build(ctx, &particles, &mut tree, &mut timer)?;
    // Right-size a first guess that was far too generous, and build again.
    let counters = tree.read_counters(ctx)?;
    let mut fitted = tree.capacities.fitted(&counters, stats.depth);
    // The 25 % to spare only as far as one binding holds (influence keys
    // and chunk bounds take 4 bytes per entry).
    let room = (limit / 4).min(u32::MAX as u64) as u32;
    if counters[counter::ENTRIES] <= room {
        fitted.entries = fitted.entries.min(room);
    }
    if tree.capacities.oversized(&fitted) {
        tree = Octree::new(ctx, fitted)?;
        let attempts = stats.attempts;
        stats = pipelines.build(ctx, &particles, &mut tree, &mut timer)?;
        stats.attempts += attempts;
    }
    let timings_ms = timer.read()?;
    Ok(BuiltOctree {
        particles,
        tree,
        stats,
        timings_ms,
    })
}
