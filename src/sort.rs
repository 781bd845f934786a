//! Stable LSD radix sort of u32 keys with u32 values on the GPU, 4 bits per
//! pass: per-tile digit histograms (`glsl/sort/histogram.comp`), one
//! exclusive scan of the digit-major histogram (`scan.rs`), and a stable
//! scatter (`glsl/sort/scatter.comp`). Deterministic: equal keys keep their
//! input order, so every run orders particles identically.

use crate::error::Result;
use crate::gpu::{Buffer, ComputeStage, Context};
use crate::scan::{CountSource, Scan, ScanScratch};
use ash::vk;

pub const TILE: u32 = 1024;
pub const RADIX_BITS: u32 = 4;
const RADIX: u32 = 1 << RADIX_BITS;

pub struct RadixSort {
    setup: ComputeStage,
    histogram: ComputeStage,
    scatter: ComputeStage,
    scan: Scan,
}

/// Scratch for sorting up to `capacity` pairs.
pub struct SortScratch {
    keys_alt: Buffer,
    values_alt: Buffer,
    histogram: Buffer,
    scan: ScanScratch,
    /// `SortControl` of glsl/shared/types.glsl: counts and dispatch arguments.
    control: Buffer,
    capacity: u32,
}

impl SortScratch {
    pub fn new(ctx: &Context, name: &str, capacity: u32) -> Result<Self> {
        let capacity = capacity.max(1);
        let tiles = capacity.div_ceil(TILE);
        Ok(SortScratch {
            keys_alt: ctx.storage_buffer(
                &format!("{name} sort keys (ping-pong)"),
                capacity as u64 * 4,
            )?,
            values_alt: ctx.storage_buffer(
                &format!("{name} sort values (ping-pong)"),
                capacity as u64 * 4,
            )?,
            histogram: ctx.storage_buffer(
                &format!("{name} sort histogram"),
                (tiles * RADIX) as u64 * 4,
            )?,
            scan: ScanScratch::new(ctx, &format!("{name} sort"), tiles * RADIX)?,
            control: ctx.storage_buffer(&format!("{name} sort control"), 32)?,
            capacity,
        })
    }

    pub fn capacity(&self) -> u32 {
        self.capacity
    }

    pub fn bytes(&self) -> u64 {
        self.keys_alt.size()
            + self.values_alt.size()
            + self.histogram.size()
            + self.scan.bytes()
            + self.control.size()
    }
}

impl RadixSort {
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(RadixSort {
            setup: ComputeStage::new(ctx, "sort/setup", &[])?,
            histogram: ComputeStage::new(ctx, "sort/histogram", &[])?,
            scatter: ComputeStage::new(ctx, "sort/scatter", &[])?,
            scan: Scan::new(ctx)?,
        })
    }

    /// Records a sort of the first `count` (key, value) pairs, the count read
    /// on the GPU (clamped to the scratch's capacity), by the low `key_bits`
    /// bits of the key; the result is left in `keys` and `values`.
    #[allow(clippy::too_many_arguments)]
    pub fn record(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        keys: &Buffer,
        values: &Buffer,
        count: CountSource,
        key_bits: u32,
        scratch: &SortScratch,
    ) {
        if key_bits == 0 {
            return;
        }
        self.setup.dispatch(
            cmd,
            &[count.buffer, &scratch.control],
            bytemuck::bytes_of(&[count.index, scratch.capacity]),
            [1, 1, 1],
        );
        ctx.compute_barrier(cmd);
        let passes = key_bits.min(32).div_ceil(RADIX_BITS);
        let mut src = (keys, values);
        let mut dst = (&scratch.keys_alt, &scratch.values_alt);
        for pass in 0..passes {
            let shift = pass * RADIX_BITS;
            self.histogram.dispatch_indirect(
                cmd,
                &[src.0, &scratch.histogram, &scratch.control],
                bytemuck::bytes_of(&shift),
                &scratch.control,
                16,
            );
            ctx.compute_barrier(cmd);
            // The histogram holds 16 entries per tile: SortControl.count.z.
            self.scan.record(
                ctx,
                cmd,
                &scratch.histogram,
                CountSource {
                    buffer: &scratch.control,
                    index: 2,
                },
                &scratch.scan,
            );
            self.scatter.dispatch_indirect(
                cmd,
                &[
                    src.0,
                    src.1,
                    dst.0,
                    dst.1,
                    &scratch.histogram,
                    &scratch.control,
                ],
                bytemuck::bytes_of(&shift),
                &scratch.control,
                16,
            );
            ctx.compute_barrier(cmd);
            std::mem::swap(&mut src, &mut dst);
        }
        if passes % 2 == 1 {
            // Odd pass count: the result sits in the ping-pong buffers.
            let region = [vk::BufferCopy::default()
                .size(scratch.keys_alt.size().min(keys.size()).min(values.size()))];
            unsafe {
                ctx.device()
                    .cmd_copy_buffer(cmd, scratch.keys_alt.raw(), keys.raw(), &region);
                ctx.device()
                    .cmd_copy_buffer(cmd, scratch.values_alt.raw(), values.raw(), &region);
            }
            ctx.compute_barrier(cmd);
        }
    }
}

/// CPU twin: a stable sort by the low `key_bits` bits, which is what the LSD
/// passes compute.
pub fn radix_sort_cpu(keys: &mut [u32], values: &mut [u32], key_bits: u32) {
    let mask = if key_bits >= 32 {
        u32::MAX
    } else {
        (1u32 << key_bits) - 1
    };
    let mut pairs: Vec<(u32, u32)> = keys.iter().copied().zip(values.iter().copied()).collect();
    pairs.sort_by_key(|(k, _)| k & mask);
    for (i, (k, v)) in pairs.into_iter().enumerate() {
        keys[i] = k;
        values[i] = v;
    }
}
