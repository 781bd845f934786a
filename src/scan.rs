//! Exclusive prefix sums of u32 on the GPU, reduce-then-scan: blocks of 1024
//! are scanned by single workgroups (subgroup scans combined through shared
//! memory, `glsl/shared/subgroup_scan.glsl`), their totals scanned the same
//! way one level up, and added back. No workgroup waits on another, so it
//! needs no forward-progress guarantee (lavapipe gives none).

use crate::error::Result;
use crate::gpu::{Buffer, ComputeStage, Context};
use ash::vk;

pub const BLOCK: u32 = 1024;

pub struct Scan {
    blocks: ComputeStage,
    add: ComputeStage,
}

/// Scratch for scanning up to a given count: one totals buffer per level.
pub struct ScanScratch {
    levels: Vec<Buffer>,
    capacity: u32,
}

impl ScanScratch {
    pub fn new(ctx: &Context, name: &str, capacity: u32) -> Result<Self> {
        let mut levels = Vec::new();
        let mut n = capacity.max(1);
        loop {
            let blocks = n.div_ceil(BLOCK);
            levels.push(ctx.storage_buffer(
                &format!("{name} scan totals level {}", levels.len()),
                blocks as u64 * 4,
            )?);
            if blocks <= 1 {
                break;
            }
            n = blocks;
        }
        Ok(ScanScratch { levels, capacity })
    }

    pub fn capacity(&self) -> u32 {
        self.capacity
    }

    pub fn bytes(&self) -> u64 {
        self.levels.iter().map(|b| b.size()).sum()
    }
}

impl Scan {
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(Scan {
            blocks: ComputeStage::new(ctx, "scan/scan_blocks", &[])?,
            add: ComputeStage::new(ctx, "scan/add_block_offsets", &[])?,
        })
    }

    /// Records an in-place exclusive scan of the first `count` u32 of `data`.
    pub fn record(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        data: &Buffer,
        count: u32,
        scratch: &ScanScratch,
    ) {
        assert!(
            count <= scratch.capacity,
            "scan of {count} elements with scratch for {}",
            scratch.capacity
        );
        self.record_level(ctx, cmd, data, count, scratch, 0);
    }

    fn record_level(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        data: &Buffer,
        count: u32,
        scratch: &ScanScratch,
        level: usize,
    ) {
        if count == 0 {
            return;
        }
        let blocks = count.div_ceil(BLOCK);
        let totals = &scratch.levels[level];
        self.blocks.dispatch(
            cmd,
            &[data, totals],
            bytemuck::bytes_of(&count),
            [blocks, 1, 1],
        );
        ctx.compute_barrier(cmd);
        if blocks > 1 {
            self.record_level(ctx, cmd, totals, blocks, scratch, level + 1);
            self.add.dispatch(
                cmd,
                &[data, totals],
                bytemuck::bytes_of(&count),
                [blocks, 1, 1],
            );
            ctx.compute_barrier(cmd);
        }
    }
}

/// CPU twin: the exclusive prefix sum (wrapping, as u32 arithmetic on the GPU).
pub fn exclusive_scan_cpu(data: &mut [u32]) {
    let mut running = 0u32;
    for v in data.iter_mut() {
        let x = *v;
        *v = running;
        running = running.wrapping_add(x);
    }
}
