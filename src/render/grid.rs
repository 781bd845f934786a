//! The basic raycaster's neighbour search: a uniform grid rebuilt on the GPU
//! each frame. Bounds (reduction), grid sizing (`glsl/grid/setup.comp`), one
//! cell key per particle (`cell_keys.comp`), a stable radix (counting) sort
//! of particle indices by cell, then each cell's range and the particles in
//! sorted order (`cell_ranges.comp`). Cells are at least as large as the
//! largest support, so a sample's neighbours lie in its 27 cells.

use crate::data::particles::GpuParticles;
use crate::error::Result;
use crate::gpu::bounds::BoundsReduce;
use crate::gpu::scan::CountSource;
use crate::gpu::sort::{RadixSort, SortScratch};
use crate::gpu::types::{Bounds, GridParams};
use crate::gpu::{Buffer, ComputeStage, Context};
use ash::vk;

/// The compute pipelines of the grid build: bounds reduction, `grid/setup`,
/// `grid/cell_keys`, the radix sort and `grid/cell_ranges`.
pub struct GridPipelines {
    bounds: BoundsReduce,
    setup: ComputeStage,
    cell_keys: ComputeStage,
    cell_ranges: ComputeStage,
    sort: RadixSort,
}

/// The grid's buffers, sized for a particle count (the table is the next
/// power of two at or above it: one slot per particle on average).
pub struct UniformGrid {
    /// Most particles the buffers hold (at least 1).
    pub capacity: u32,
    /// Slots of the cell table, a power of two >= 2; cells hash into slots when
    /// the domain has more cells than slots.
    pub table_size: u32,
    /// Per-workgroup partial `Bounds` of the reduction.
    pub partials: Buffer,
    /// The reduced `Bounds` of the supports (lo, hi, largest and smallest h, count).
    pub bounds: Buffer,
    /// The `GridParams` that `grid/setup.comp` derives from the bounds.
    pub params: Buffer,
    keys: Buffer,
    /// Particle index of each sorted position (cell order).
    pub order: Buffer,
    /// Per table slot: first sorted index of its run of particles (`u32`).
    pub cell_start: Buffer,
    /// Per table slot: one past its last sorted index (`u32`); equal to start when empty.
    pub cell_end: Buffer,
    /// The particles' xyz position and support h in sorted order (RGBA32F texels).
    pub sorted_pos_h: Buffer,
    /// The rendered value in sorted order (R32F texels).
    pub sorted_value: Buffer,
    /// The volume m / rho in sorted order (R32F texels).
    pub sorted_volume: Buffer,
    sort_scratch: SortScratch,
    /// The particle count, for the count-driven sort.
    counts: Buffer,
}

impl GridPipelines {
    /// Creates the grid build's pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(GridPipelines {
            bounds: BoundsReduce::new(ctx)?,
            setup: ComputeStage::new(ctx, "grid/setup", &[])?,
            cell_keys: ComputeStage::new(ctx, "grid/cell_keys", &[])?,
            cell_ranges: ComputeStage::new(ctx, "grid/cell_ranges", &[])?,
            sort: RadixSort::new(ctx)?,
        })
    }

    /// Records the whole grid build for `particles` into `cmd`.
    pub fn record(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        particles: &GpuParticles,
        grid: &UniformGrid,
    ) {
        self.record_on(
            ctx,
            cmd,
            [&particles.pos_h, &particles.value, &particles.volume],
            particles.count,
            grid,
        );
    }

    /// The grid build over `n` particles given as (pos_h, value, volume)
    /// buffers (the SPH solver builds it over its predicted positions).
    pub fn record_on(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        [pos_h, value, volume]: [&Buffer; 3],
        n: u32,
        grid: &UniformGrid,
    ) {
        assert!(
            n <= grid.capacity,
            "grid built for {} particles, given {n}",
            grid.capacity
        );
        self.bounds
            .record(ctx, cmd, pos_h, n, &grid.partials, &grid.bounds);
        self.setup.dispatch(
            cmd,
            &[&grid.bounds, &grid.params],
            bytemuck::bytes_of(&grid.table_size),
            [1, 1, 1],
        );
        ctx.cmd_fill(cmd, &grid.cell_start, 0);
        ctx.cmd_fill(cmd, &grid.cell_end, 0);
        ctx.cmd_write_u32(cmd, &grid.counts, 0, &[n]);
        ctx.compute_barrier(cmd);
        if n == 0 {
            return;
        }
        self.cell_keys.dispatch(
            cmd,
            &[pos_h, &grid.params, &grid.keys, &grid.order],
            bytemuck::bytes_of(&n),
            [self.cell_keys.groups_for(n), 1, 1],
        );
        ctx.compute_barrier(cmd);
        let count = CountSource {
            buffer: &grid.counts,
            index: 0,
        };
        self.sort.record(
            ctx,
            cmd,
            &grid.keys,
            &grid.order,
            count,
            // One bit above the slots: empty particles (h <= 0) sort last.
            grid.table_size.trailing_zeros() + 1,
            &grid.sort_scratch,
        );
        self.cell_ranges.dispatch(
            cmd,
            &[
                &grid.keys,
                &grid.order,
                &grid.cell_start,
                &grid.cell_end,
                pos_h,
                value,
                volume,
                &grid.sorted_pos_h,
                &grid.sorted_value,
                &grid.sorted_volume,
            ],
            bytemuck::bytes_of(&[n, grid.table_size]),
            [self.cell_ranges.groups_for(n), 1, 1],
        );
        ctx.compute_barrier(cmd);
    }
}

impl UniformGrid {
    /// A grid for up to `capacity` particles; its table is the next power of two
    /// at or above `capacity` (at least 2).
    pub fn new(ctx: &Context, capacity: u32) -> Result<Self> {
        Self::with_table(ctx, capacity, 0)
    }

    /// A grid whose table holds at least `min_table` slots (a caller that
    /// knows how many cells its domain has keeps the grid dense).
    pub fn with_table(ctx: &Context, capacity: u32, min_table: u32) -> Result<Self> {
        let capacity = capacity.max(1);
        let table_size = capacity.max(min_table).next_power_of_two().max(2);
        let n = capacity as u64;
        Ok(UniformGrid {
            capacity,
            table_size,
            partials: ctx.storage_buffer(
                "grid bounds partials",
                BoundsReduce::partial_count(capacity) as u64 * std::mem::size_of::<Bounds>() as u64,
            )?,
            bounds: ctx.storage_buffer("grid bounds", std::mem::size_of::<Bounds>() as u64)?,
            params: ctx.storage_buffer("grid params", std::mem::size_of::<GridParams>() as u64)?,
            keys: ctx.storage_buffer("grid cell keys", n * 4)?,
            order: ctx.storage_buffer("grid particle order", n * 4)?,
            cell_start: ctx.storage_buffer("grid cell start", table_size as u64 * 4)?,
            cell_end: ctx.storage_buffer("grid cell end", table_size as u64 * 4)?,
            sorted_pos_h: ctx
                .storage_buffer("grid sorted pos_h", n * 16)?
                .with_texel_format(vk::Format::R32G32B32A32_SFLOAT)?,
            sorted_value: ctx
                .storage_buffer("grid sorted value", n * 4)?
                .with_texel_format(vk::Format::R32_SFLOAT)?,
            sorted_volume: ctx
                .storage_buffer("grid sorted volume", n * 4)?
                .with_texel_format(vk::Format::R32_SFLOAT)?,
            sort_scratch: SortScratch::new(ctx, "grid", capacity)?,
            counts: ctx.storage_buffer("grid counts", 16)?,
        })
    }

    /// Bytes of GPU memory the grid holds.
    pub fn bytes(&self) -> u64 {
        [
            &self.partials,
            &self.bounds,
            &self.params,
            &self.keys,
            &self.order,
            &self.cell_start,
            &self.cell_end,
            &self.sorted_pos_h,
            &self.sorted_value,
            &self.sorted_volume,
        ]
        .iter()
        .map(|b| b.size())
        .sum::<u64>()
            + self.sort_scratch.bytes()
    }
}

// ---- CPU twins (f32, mirroring glsl/grid/*.comp) --------------------------

/// CPU twin of `grid/setup.comp`.
pub fn grid_setup(b: &Bounds, table_size: u32) -> GridParams {
    let extent = [0, 1, 2].map(|a| (b.hi[a] - b.lo[a]).max(0.0));
    let max_extent = extent[0].max(extent[1]).max(extent[2]);
    let mut cell = b.lo[3].max(max_extent / 1024.0);
    if !(cell > 0.0) || b.count[0] == 0 {
        cell = 1.0;
    }
    let dims = extent.map(|e| (e / cell).ceil().clamp(1.0, 1024.0) as u32);
    let cells = dims[0] * dims[1] * dims[2];
    GridParams {
        origin_cell: [b.lo[0], b.lo[1], b.lo[2], cell],
        dims_mask: [dims[0], dims[1], dims[2], table_size - 1],
        flags: [(cells <= table_size) as u32, cells, 0, 0],
    }
}

/// CPU twin of `grid_cell_unclamped` + clamp in `grid/cell_keys.comp`.
pub fn grid_cell(p: [f32; 3], g: &GridParams) -> [i32; 3] {
    [0, 1, 2].map(|a| {
        (((p[a] - g.origin_cell[a]) / g.origin_cell[3]).floor() as i32)
            .clamp(0, g.dims_mask[a] as i32 - 1)
    })
}

fn grid_hash(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846ca68b);
    x ^= x >> 16;
    x
}

/// CPU twin of `grid_slot`.
pub fn grid_slot(c: [i32; 3], g: &GridParams) -> u32 {
    let linear =
        (c[0] as u32)
            .wrapping_add(g.dims_mask[0].wrapping_mul(
                (c[1] as u32).wrapping_add(g.dims_mask[1].wrapping_mul(c[2] as u32)),
            ));
    if g.flags[0] != 0 {
        linear
    } else {
        grid_hash(linear) & g.dims_mask[3]
    }
}

/// CPU twin of `grid/cell_keys.comp`: (slot, particle index) per particle.
pub fn grid_cell_keys(pos_h: &[[f32; 4]], g: &GridParams) -> (Vec<u32>, Vec<u32>) {
    let keys = pos_h
        .iter()
        .map(|p| {
            if p[3] > 0.0 {
                grid_slot(grid_cell([p[0], p[1], p[2]], g), g)
            } else {
                g.dims_mask[3] + 1
            }
        })
        .collect();
    (keys, (0..pos_h.len() as u32).collect())
}

/// CPU twin of the range half of `grid/cell_ranges.comp`.
pub fn grid_cell_ranges(sorted_keys: &[u32], table_size: u32) -> (Vec<u32>, Vec<u32>) {
    let mut start = vec![0u32; table_size as usize];
    let mut end = vec![0u32; table_size as usize];
    for (i, k) in sorted_keys.iter().enumerate() {
        if *k >= table_size {
            continue; // an empty particle's key
        }
        if i == 0 || sorted_keys[i - 1] != *k {
            start[*k as usize] = i as u32;
        }
        if i + 1 == sorted_keys.len() || sorted_keys[i + 1] != *k {
            end[*k as usize] = i as u32 + 1;
        }
    }
    (start, end)
}
