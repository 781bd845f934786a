//! Stable LSD radix sort of u32 keys with u32 values on the GPU, 8 bits per
//! pass (4 where shared memory is too small): per-tile digit histograms
//! (`glsl/sort/histogram.comp`), one exclusive scan of the digit-major
//! histogram (`scan.rs`), and a stable scatter (`glsl/sort/scatter.comp`)
//! that ranks each key among its subgroup's equal digits with ballots, in O(1)
//! per key. Reduce-then-scan: no workgroup waits on another. Deterministic:
//! equal keys keep their input order, so every run orders particles
//! identically.

use crate::error::Result;
use crate::gpu::scan::{CountSource, Scan, ScanScratch};
use crate::gpu::{Buffer, ComputeStage, Context, DeviceInfo};
use ash::vk;

/// Keys per workgroup (`TILE` of glsl/sort/digits.glsl).
pub const TILE: u32 = 16384;
/// The largest digit; the histogram is sized for it.
pub const MAX_DIGIT_BITS: u32 = 8;
const MAX_RADIX: u32 = 1 << MAX_DIGIT_BITS;
/// Subgroups per workgroup the shape aims for.
const SUBGROUPS_PER_WORKGROUP: u32 = 8;

/// The sort's specialization on a device: its workgroup, how many subgroups
/// it may hold, and the digit size whose per-subgroup counts fit in shared
/// memory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SortShape {
    /// Invocations per workgroup (spec constant 0): eight subgroups of the smallest
    /// size, at least one of the largest, within the device limit.
    pub workgroup_size: u32,
    /// Subgroups a workgroup holds at the smallest subgroup size (spec constant 1);
    /// the scatter's shared counts are sized for it.
    pub max_subgroups: u32,
    /// Key bits sorted per pass, 8 or 4 (spec constant 2).
    pub digit_bits: u32,
}

impl SortShape {
    /// The shape for a device: 8-bit digits where shared memory allows, 4 otherwise.
    pub fn for_device(info: &DeviceInfo) -> Self {
        Self::with_digit_bits(info, MAX_DIGIT_BITS)
    }

    /// The shape with at most `digit_bits` (4 or 8) bits per pass.
    pub fn with_digit_bits(info: &DeviceInfo, digit_bits: u32) -> Self {
        let min_subgroup = info.min_subgroup_size.max(1);
        let max_subgroup = info.max_subgroup_size.max(min_subgroup);
        let workgroup_size = (SUBGROUPS_PER_WORKGROUP * min_subgroup)
            .max(max_subgroup)
            .min(info.max_workgroup_invocations.max(max_subgroup));
        let max_subgroups = (workgroup_size / min_subgroup).max(1);
        // The scatter's per-subgroup counts plus the histogram's tile counts.
        let shared = |bits: u32| (max_subgroups + 1) * (1u32 << bits) * 4;
        let digit_bits = if digit_bits >= 8 && shared(8) <= info.max_shared_memory_bytes {
            8
        } else {
            4
        };
        SortShape {
            workgroup_size,
            max_subgroups,
            digit_bits,
        }
    }

    /// The specialization constants of `sort/histogram` and `sort/scatter`.
    pub fn specialization(&self) -> [(u32, u32); 3] {
        [
            (0, self.workgroup_size),
            (1, self.max_subgroups),
            (2, self.digit_bits),
        ]
    }

    /// Digit values per pass, `1 << digit_bits` (histogram bins per tile).
    pub fn radix(&self) -> u32 {
        1 << self.digit_bits
    }

    /// Passes for `key_bits` bits.
    pub fn passes(&self, key_bits: u32) -> u32 {
        key_bits.min(32).div_ceil(self.digit_bits)
    }
}

/// The sort's pipelines (`sort/setup`, `sort/histogram`, `sort/scatter` and a
/// [`Scan`]) for one [`SortShape`]; record it with any [`SortScratch`].
pub struct RadixSort {
    shape: SortShape,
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
    /// Allocates scratch for sorts of up to `capacity` pairs (at least 1), buffers
    /// named after `name`. Sized for 8-bit digits, so it serves either shape.
    pub fn new(ctx: &Context, name: &str, capacity: u32) -> Result<Self> {
        let capacity = capacity.max(1);
        let entries = capacity.div_ceil(TILE) * MAX_RADIX;
        Ok(SortScratch {
            keys_alt: ctx.storage_buffer(
                &format!("{name} sort keys (ping-pong)"),
                capacity as u64 * 4,
            )?,
            values_alt: ctx.storage_buffer(
                &format!("{name} sort values (ping-pong)"),
                capacity as u64 * 4,
            )?,
            histogram: ctx.storage_buffer(&format!("{name} sort histogram"), entries as u64 * 4)?,
            scan: ScanScratch::new(ctx, &format!("{name} sort"), entries)?,
            control: ctx.storage_buffer(&format!("{name} sort control"), 32)?,
            capacity,
        })
    }

    /// The most pairs a sort with this scratch handles; longer counts are clamped.
    pub fn capacity(&self) -> u32 {
        self.capacity
    }

    /// `capacity` words that no sort needs between sorts (the ping-pong
    /// keys): a caller may use them as scratch whose contents a later sort
    /// overwrites.
    pub fn spare_keys(&self) -> &Buffer {
        &self.keys_alt
    }

    /// Device memory the scratch buffers take, in bytes.
    pub fn bytes(&self) -> u64 {
        self.keys_alt.size()
            + self.values_alt.size()
            + self.histogram.size()
            + self.scan.bytes()
            + self.control.size()
    }
}

impl RadixSort {
    /// Creates the sort with the shape [`SortShape::for_device`] picks for `ctx`.
    pub fn new(ctx: &Context) -> Result<Self> {
        Self::with_shape(ctx, SortShape::for_device(ctx.info()))
    }

    /// A sort with a chosen shape (tests use it to run the 4-bit path on a
    /// device that would pick 8).
    pub fn with_shape(ctx: &Context, shape: SortShape) -> Result<Self> {
        let spec = shape.specialization();
        Ok(RadixSort {
            shape,
            setup: ComputeStage::new(ctx, "sort/setup", &[])?,
            histogram: ComputeStage::new(ctx, "sort/histogram", &spec)?,
            scatter: ComputeStage::new(ctx, "sort/scatter", &spec)?,
            scan: Scan::new(ctx)?,
        })
    }

    /// The shape the pipelines were specialized for.
    pub fn shape(&self) -> SortShape {
        self.shape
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
            bytemuck::bytes_of(&[count.index, scratch.capacity, TILE, self.shape.radix()]),
            [1, 1, 1],
        );
        ctx.compute_barrier(cmd);
        let key_bits = key_bits.min(32);
        let passes = self.shape.passes(key_bits);
        let mut src = (keys, values);
        let mut dst = (&scratch.keys_alt, &scratch.values_alt);
        for pass in 0..passes {
            let shift = pass * self.shape.digit_bits;
            let bits = (key_bits - shift).min(self.shape.digit_bits);
            let push = [shift, (1u32 << bits) - 1];
            self.histogram.dispatch_indirect(
                cmd,
                &[src.0, &scratch.histogram, &scratch.control],
                bytemuck::bytes_of(&push),
                &scratch.control,
                16,
            );
            ctx.compute_barrier(cmd);
            // RADIX entries per tile: SortControl.count.z.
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
                bytemuck::bytes_of(&push),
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
