//! Exclusive prefix sums of u32 on the GPU, reduce-then-scan: blocks of 1024
//! are scanned by single workgroups (subgroup scans combined through shared
//! memory, `glsl/shared/subgroup_scan.glsl`), their totals scanned the same
//! way one level up, and added back. No workgroup waits on another, so it
//! needs no forward-progress guarantee (lavapipe has none). The element count
//! is read on the GPU (`glsl/scan/setup.comp`), so a count computed by an
//! earlier stage never travels to the host; every pass is an indirect dispatch.

use crate::error::Result;
use crate::gpu::{Buffer, ComputeStage, Context};
use ash::vk;

/// Elements one workgroup scans (`BLOCK` of glsl/scan/scan_blocks.comp).
pub const BLOCK: u32 = 1024;
/// Levels of the scan's hierarchy (1024^4 elements).
pub const MAX_LEVELS: usize = 4;
/// Byte offsets in the `ScanControl` block of glsl/shared/types.glsl.
const LEVEL_BYTES: u64 = 48;
const SCAN_GROUPS_OFFSET: u64 = 16 + 16;
const ADD_GROUPS_OFFSET: u64 = 16 + 32;

/// Where a GPU stage finds a count: `buffer` as u32 array, element `index`.
#[derive(Clone, Copy)]
pub struct CountSource<'a> {
    /// The buffer holding the count.
    pub buffer: &'a Buffer,
    /// Index of the count in `buffer`, in u32 elements (not bytes).
    pub index: u32,
}

/// The scan's three pipelines (`scan/setup`, `scan/scan_blocks`,
/// `scan/add_block_offsets`), created once and recorded with any [`ScanScratch`].
pub struct Scan {
    setup: ComputeStage,
    blocks: ComputeStage,
    add: ComputeStage,
}

/// Scratch for scanning up to a given count: one totals buffer per level and
/// the control block (its first u32 is the grand total after the scan).
pub struct ScanScratch {
    levels: Vec<Buffer>,
    /// `ScanControl` of glsl/shared/types.glsl: the grand total, then per level the
    /// count and the indirect dispatch arguments.
    pub control: Buffer,
    capacity: u32,
}

impl ScanScratch {
    /// Allocates scratch for scans of up to `capacity` elements, buffers named after
    /// `name`; at most [`MAX_LEVELS`] levels.
    pub fn new(ctx: &Context, name: &str, capacity: u32) -> Result<Self> {
        let mut levels = Vec::new();
        let mut n = capacity.max(1);
        loop {
            let blocks = n.div_ceil(BLOCK);
            levels.push(ctx.storage_buffer(
                &format!("{name} scan totals level {}", levels.len()),
                blocks as u64 * 4,
            )?);
            if blocks <= 1 || levels.len() == MAX_LEVELS {
                break;
            }
            n = blocks;
        }
        let control = ctx.storage_buffer(
            &format!("{name} scan control"),
            16 + LEVEL_BYTES * MAX_LEVELS as u64,
        )?;
        Ok(ScanScratch {
            levels,
            control,
            capacity,
        })
    }

    /// The element count given at creation; longer scans are clamped to it.
    pub fn capacity(&self) -> u32 {
        self.capacity
    }

    /// Device memory the scratch buffers take, in bytes.
    pub fn bytes(&self) -> u64 {
        self.levels.iter().map(|b| b.size()).sum::<u64>() + self.control.size()
    }
}

impl Scan {
    /// Creates the three pipelines on `ctx`.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Scan {
            setup: ComputeStage::new(ctx, "scan/setup", &[])?,
            blocks: ComputeStage::new(ctx, "scan/scan_blocks", &[])?,
            add: ComputeStage::new(ctx, "scan/add_block_offsets", &[])?,
        })
    }

    /// Records an in-place exclusive scan of the first `count` u32 of `data`
    /// (clamped to the scratch's capacity). The grand total lands in the
    /// first u32 of `scratch.control`.
    pub fn record(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        data: &Buffer,
        count: CountSource,
        scratch: &ScanScratch,
    ) {
        self.setup.dispatch(
            cmd,
            &[count.buffer, &scratch.control],
            bytemuck::bytes_of(&[count.index, scratch.capacity]),
            [1, 1, 1],
        );
        ctx.compute_barrier(cmd);
        let levels = scratch.levels.len();
        for level in 0..levels {
            let input = if level == 0 {
                data
            } else {
                &scratch.levels[level - 1]
            };
            self.blocks.dispatch_indirect(
                cmd,
                &[input, &scratch.levels[level], &scratch.control],
                bytemuck::bytes_of(&(level as u32)),
                &scratch.control,
                SCAN_GROUPS_OFFSET + LEVEL_BYTES * level as u64,
            );
            ctx.compute_barrier(cmd);
        }
        for level in (0..levels.saturating_sub(1)).rev() {
            let target = if level == 0 {
                data
            } else {
                &scratch.levels[level - 1]
            };
            self.add.dispatch_indirect(
                cmd,
                &[target, &scratch.levels[level], &scratch.control],
                bytemuck::bytes_of(&(level as u32)),
                &scratch.control,
                ADD_GROUPS_OFFSET + LEVEL_BYTES * level as u64,
            );
            ctx.compute_barrier(cmd);
        }
    }
}

/// CPU twin: the exclusive prefix sum (wrapping, as u32 arithmetic on the GPU).
pub fn exclusive_scan_cpu(data: &mut [u32]) -> u32 {
    let mut running = 0u32;
    for v in data.iter_mut() {
        let x = *v;
        *v = running;
        running = running.wrapping_add(x);
    }
    running
}
