//! Step 1 of every build: the bounding box of the particles' supports, a
//! two-pass parallel reduction (`glsl/bounds/reduce.comp`, `finish.comp`).

use crate::error::Result;
use crate::gpu::types::Bounds;
use crate::gpu::{Buffer, ComputeStage, Context};
use ash::vk;

/// Particles each workgroup of the first pass reduces.
const PER_WORKGROUP: u32 = 256 * 16;

/// The two bounds pipelines (`bounds/reduce`, `bounds/finish`), created once and
/// recorded per build.
pub struct BoundsReduce {
    reduce: ComputeStage,
    finish: ComputeStage,
}

impl BoundsReduce {
    /// Creates both pipelines on `ctx`.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(BoundsReduce {
            reduce: ComputeStage::new(ctx, "bounds/reduce", &[])?,
            finish: ComputeStage::new(ctx, "bounds/finish", &[])?,
        })
    }

    /// Workgroups of the first pass for `count` particles (at least 1): how many
    /// [`Bounds`] the `partials` buffer of [`BoundsReduce::record`] must hold.
    pub fn partial_count(count: u32) -> u32 {
        count.div_ceil(PER_WORKGROUP).max(1)
    }

    /// Records the reduction of `pos_h` (count particles) into `result` (one [`Bounds`]).
    pub fn record(
        &self,
        ctx: &Context,
        cmd: vk::CommandBuffer,
        pos_h: &Buffer,
        count: u32,
        partials: &Buffer,
        result: &Buffer,
    ) {
        let groups = Self::partial_count(count);
        self.reduce.dispatch(
            cmd,
            &[pos_h, partials],
            bytemuck::bytes_of(&[count, PER_WORKGROUP]),
            [groups, 1, 1],
        );
        ctx.compute_barrier(cmd);
        self.finish.dispatch(
            cmd,
            &[partials, result],
            bytemuck::bytes_of(&groups),
            [1, 1, 1],
        );
        ctx.compute_barrier(cmd);
    }
}

/// CPU twin of the two passes: the same min/max, exact in any order; slots
/// with h <= 0 (empty simulation slots) are skipped.
pub fn bounds_reduce(pos_h: &[[f32; 4]]) -> Bounds {
    let big = 3.0e38f32;
    let mut b = Bounds {
        lo: [big, big, big, -big],
        hi: [-big, -big, -big, big],
        count: [0; 4],
    };
    for p in pos_h.iter().filter(|p| p[3] > 0.0) {
        for a in 0..3 {
            b.lo[a] = b.lo[a].min(p[a] - p[3]);
            b.hi[a] = b.hi[a].max(p[a] + p[3]);
        }
        b.lo[3] = b.lo[3].max(p[3]);
        b.hi[3] = b.hi[3].min(p[3]);
        b.count[0] += 1;
    }
    b
}
