//! Sampling a regular lattice of points on the GPU through bricks of it:
//! the column projections of `project` and the planes and boxes of `slice`
//! and `grid`. Each particle is binned into the bricks of points its support
//! may reach (`lattice/count`, a scan, `lattice/pairs`, a stable radix sort
//! of the (brick, particle) pairs by brick, `lattice/ranges`), then every
//! point sums its brick's list (`lattice/gather`): a workgroup is a block of
//! points inside one brick, so a subgroup reads one pair per invocation
//! per round and shares them by shuffle, each invocation testing it at
//! 32 points of a slice or a projection, 16 of a grid. The twins are the f64 reference
//! field and `projection::project_reference`.

use crate::data::field::{ColumnKernel, Interpolant, Kernel};
use crate::data::particles::ParticleSet;
use crate::error::{Error, Result};
use crate::gpu::scan::{CountSource, Scan, ScanScratch};
use crate::gpu::sort::{RadixSort, SortScratch};
use crate::gpu::{Buffer, ComputeStage, Context, GpuTimer};
use crate::render::stats::stage_ms;
use crate::render::{finish_passes, MAX_PASSES, PASS_BUDGET};
use ash::vk;
use std::cell::Cell;

/// A coordinate axis: the line of sight of a projection, the normal of a slice.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Axis {
    /// x.
    X,
    /// y.
    Y,
    /// z.
    Z,
}

impl Axis {
    /// The axis's index: x 0, y 1, z 2.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }

    /// The image's (horizontal, vertical) axes: the other two in cyclic
    /// order (z: (x, y), x: (y, z), y: (z, x)).
    pub fn image_axes(self) -> (usize, usize) {
        let a = self.index();
        ((a + 1) % 3, (a + 2) % 3)
    }
}

/// A regular lattice of points in the world axes `axes` (a0, a1, a2):
/// point (i0, i1, i2) at `first + i * spacing`, output index
/// `(i2 * n1 + i1) * n0 + i0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lattice {
    /// The world axis (0 x, 1 y, 2 z) of each lattice axis.
    pub axes: [usize; 3],
    /// Point (0, 0, 0), in the lattice's axes.
    pub first: [f64; 3],
    /// The step along each lattice axis.
    pub spacing: [f64; 3],
    /// Points along each lattice axis.
    pub dims: [u32; 3],
    /// A column lattice (one point along a2): each point integrates the
    /// particles along a2 (`project`), else eq. (1) at the points.
    pub column: bool,
}

impl Lattice {
    /// The pixel centres of a slice at `axis = at` (`app::resample::slice_points`' layout).
    pub fn plane(axis: Axis, at: f64, window: [f64; 4], width: u32, height: u32) -> Self {
        let (u, v) = axis.image_axes();
        let (dx, dy) = (
            (window[1] - window[0]) / width as f64,
            (window[3] - window[2]) / height as f64,
        );
        Lattice {
            axes: [u, v, axis.index()],
            first: [window[0] + 0.5 * dx, window[2] + 0.5 * dy, at],
            spacing: [dx, dy, 1.0],
            dims: [width, height, 1],
            column: false,
        }
    }

    /// The cell centres of a box `[x0, x1, y0, y1, z0, z1]` of `size` cells, C order with i along x.
    pub fn cells(bounds: [f64; 6], size: [u32; 3]) -> Self {
        let d = [0, 1, 2].map(|a| (bounds[2 * a + 1] - bounds[2 * a]) / size[a] as f64);
        Lattice {
            axes: [0, 1, 2],
            first: [0, 1, 2].map(|a| bounds[2 * a] + 0.5 * d[a]),
            spacing: d,
            dims: size,
            column: false,
        }
    }

    /// Points in all.
    pub fn len(&self) -> u64 {
        self.dims.iter().map(|d| *d as u64).product()
    }

    /// Whether the lattice has no point.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The gather workgroup's block of points: 64 invocations, each
    /// summing 4x8 points on a one-layer lattice (a block of 32x64x1),
    /// else 2x2x4 (8x8x16) (`lattice_block` in glsl/lattice/common.glsl).
    pub fn block(&self) -> [u32; 3] {
        if self.dims[2] == 1 {
            [32, 64, 1]
        } else {
            [8, 8, 16]
        }
    }
}

/// The bricks of a lattice: each a multiple of the workgroup's block, about
/// half the median support, at most [`MAX_BRICKS`] of them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Bricks {
    /// A brick's edge in points along each lattice axis.
    pub edge: [u32; 3],
    /// Bricks along each lattice axis.
    pub counts: [u32; 3],
}

/// Most bricks a lattice is cut into: bounds each particle's loop over its
/// bricks within lavapipe's 65535 loop iterations per SIMD batch.
pub const MAX_BRICKS: u32 = 32768;
/// Most (brick, particle) pairs: 4 bytes each in keys and in order (and the
/// sort's scratch), well within lavapipe's 128 MiB per storage buffer.
pub const MAX_PAIRS: u64 = 16 << 20;

impl Bricks {
    /// Bricks for `set` on `lattice`, `grow` times (a power of two) the
    /// median support's edge.
    pub fn for_lattice(set: &ParticleSet, lattice: &Lattice, grow: u32) -> Self {
        let mut h: Vec<f32> = set.support.iter().copied().filter(|h| *h > 0.0).collect();
        let median = if h.is_empty() {
            0.0
        } else {
            let mid = h.len() / 2;
            *h.select_nth_unstable_by(mid, f32::total_cmp).1 as f64
        };
        let block = lattice.block();
        let mut edge = [0, 1, 2].map(|a| {
            // Half the median support: a brick's list then holds about 3.7
            // times the pairs a point uses ((b + 2h)^3 over 4/3 pi h^3; more
            // where a block is larger than b), and a particle about 6^3
            // pairs.
            let span = if lattice.spacing[a] > 0.0 {
                0.5 * median / lattice.spacing[a]
            } else {
                1.0
            };
            let b = block[a];
            let e = ((span / b as f64).round().max(1.0) as u32).saturating_mul(grow) * b;
            e.min(lattice.dims[a].next_multiple_of(b))
        });
        loop {
            let counts = [0, 1, 2].map(|a| lattice.dims[a].div_ceil(edge[a]));
            let total: u64 = counts.iter().map(|c| *c as u64).product();
            if total <= MAX_BRICKS as u64 {
                return Bricks { edge, counts };
            }
            // Grow the edge with the most bricks.
            let a = (0..3).max_by_key(|a| counts[*a]).unwrap_or(0);
            edge[a] *= 2;
        }
    }

    /// Bricks in all.
    pub fn total(&self) -> u32 {
        self.counts.iter().product()
    }
}

/// What a lattice sampling cost.
#[derive(Clone, Debug, Default)]
pub struct LatticeTimes {
    /// Milliseconds (GPU timestamps) of the binning (boxes, scan, pairs,
    /// sort, lists) and of the gathers' first submission; later resumed
    /// passes are not in it.
    pub build_ms: f64,
    /// See `build_ms`.
    pub cast_ms: f64,
    /// Passes the gathers took.
    pub passes: u32,
    /// (brick, particle) pairs the lists hold.
    pub pairs: u64,
    /// The bricks.
    pub bricks: Option<Bricks>,
    /// GPU bytes held.
    pub memory_bytes: u64,
}

/// The push constants of glsl/lattice/common.glsl.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct LatticePush {
    first: [f32; 4],
    spacing: [f32; 4],
    dims: [u32; 4],
    brick: [u32; 4],
    bricks: [u32; 4],
    mode: [u32; 4],
    budget: u32,
}

/// Gather passes per submission after the first, which records pass 0
/// alone: most lattices finish there, and on lavapipe 7 passes with nothing
/// to do still cost 2-5 ms (a dispatch and two barriers each). A pass after
/// the first launches blocks only where the one before left points
/// unfinished (lattice/pass_args).
const PASSES_PER_SUBMIT: u32 = 8;

/// The bricked sampler's pipelines; the gather's variants (mode, kernel,
/// finite factors, layered: specialization constants) are created on first use.
pub struct LatticeSampler {
    count: ComputeStage,
    pairs: ComputeStage,
    ranges: ComputeStage,
    blocks: ComputeStage,
    dispatch: ComputeStage,
    pass_args: ComputeStage,
    gathers: std::cell::RefCell<Vec<([u32; 4], std::rc::Rc<ComputeStage>)>>,
    scan: Scan,
    sort: RadixSort,
}

impl LatticeSampler {
    /// Creates the pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(LatticeSampler {
            count: ComputeStage::new(ctx, "lattice/count", &[])?,
            pairs: ComputeStage::new(ctx, "lattice/pairs", &[])?,
            ranges: ComputeStage::new(ctx, "lattice/ranges", &[])?,
            blocks: ComputeStage::new(ctx, "lattice/blocks", &[])?,
            dispatch: ComputeStage::new(ctx, "lattice/dispatch", &[])?,
            pass_args: ComputeStage::new(ctx, "lattice/pass_args", &[])?,
            gathers: Default::default(),
            scan: Scan::new(ctx)?,
            sort: RadixSort::new(ctx)?,
        })
    }

    fn gather(&self, ctx: &Context, key: [u32; 4]) -> Result<std::rc::Rc<ComputeStage>> {
        if let Some((_, g)) = self.gathers.borrow().iter().find(|(k, _)| *k == key) {
            return Ok(g.clone());
        }
        let spec = [(0, key[0]), (1, key[1]), (2, key[2]), (3, key[3])];
        let g = std::rc::Rc::new(ComputeStage::new(ctx, "lattice/gather", &spec)?);
        self.gathers.borrow_mut().push((key, g.clone()));
        Ok(g)
    }

    /// The sums at every point of `lattice`, as (numerator, denominator):
    /// columns of `w q Y` and `w Y`, or eq. (1)'s sums of `q` (`w q` with
    /// the SPH interpolant, w the volumes) and the kernel weights.
    #[allow(clippy::too_many_arguments)]
    pub fn sample(
        &self,
        ctx: &Context,
        set: &ParticleSet,
        q: &[f32],
        w: &[f32],
        kernel: Kernel,
        interpolant: Interpolant,
        lattice: &Lattice,
    ) -> Result<(Vec<[f32; 2]>, LatticeTimes)> {
        let points = lattice.len();
        if points == 0 || points > u32::MAX as u64 / 2 {
            return Err(Error::Invalid(format!(
                "a lattice of {:?} points",
                lattice.dims
            )));
        }
        let n = set.len();
        if q.len() != n || w.len() != n {
            return Err(Error::Invalid(
                "one value and one weight per particle are needed".into(),
            ));
        }
        let [a0, a1, a2] = lattice.axes;
        let pos_h: Vec<[f32; 4]> = set
            .positions
            .iter()
            .zip(&set.support)
            .map(|(p, h)| [p[a0], p[a1], p[a2], *h])
            .collect();
        let memory = Cell::new(0u64);
        let held = |b: Buffer| {
            memory.set(memory.get() + b.size());
            b
        };
        let pos_h_values = pos_h;
        let pos_h = held(
            ctx.upload_buffer(
                "lattice particles (a0, a1, a2, h)",
                bytemuck::cast_slice(&pos_h_values),
            )?
            .with_texel_format(vk::Format::R32G32B32A32_SFLOAT)?,
        );
        // What a unit of kernel shape at a point adds to the gather's two
        // sums, and 1 / h (gather.comp's factors), in f64 and then rounded.
        let sph = interpolant == Interpolant::Sph;
        let norm = kernel.norm();
        let factors: Vec<[f32; 4]> = (0..n)
            .map(|i| {
                let h = set.support[i] as f64;
                let inv_h = if h > 0.0 { 1.0 / h } else { 0.0 };
                let (qi, wi) = (q[i] as f64, w[i] as f64);
                let (num, den) = if lattice.column {
                    let s = wi * inv_h * inv_h;
                    (s * qi, s)
                } else {
                    let s = norm * inv_h * inv_h * inv_h;
                    (if sph { wi * qi * s } else { qi * s }, s)
                };
                [num as f32, den as f32, inv_h as f32, 0.0]
            })
            .collect();
        let inputs_finite = [&pos_h_values, &factors]
            .iter()
            .all(|a| a.iter().flatten().all(|v| v.is_finite()));
        let factors = held(
            ctx.upload_buffer(
                "lattice particle factors (numerator, denominator per shape, 1/h)",
                bytemuck::cast_slice(&factors),
            )?
            .with_texel_format(vk::Format::R32G32B32A32_SFLOAT)?,
        );
        let offsets = held(ctx.storage_buffer("lattice bricks per particle", n.max(1) as u64 * 4)?);
        let count_buf =
            held(ctx.upload_buffer("lattice particle count", bytemuck::bytes_of(&(n as u32)))?);
        let scan_scratch = ScanScratch::new(ctx, "lattice", n.max(1) as u32)?;
        memory.set(memory.get() + scan_scratch.bytes());
        let push_for = |bricks: &Bricks, pairs: u64| LatticePush {
            first: [
                lattice.first[0] as f32,
                lattice.first[1] as f32,
                lattice.first[2] as f32,
                0.0,
            ],
            spacing: [
                lattice.spacing[0] as f32,
                lattice.spacing[1] as f32,
                lattice.spacing[2] as f32,
                0.0,
            ],
            dims: [lattice.dims[0], lattice.dims[1], lattice.dims[2], n as u32],
            brick: [
                bricks.edge[0],
                bricks.edge[1],
                bricks.edge[2],
                bricks.counts[0],
            ],
            bricks: [
                bricks.counts[1],
                bricks.counts[2],
                ColumnKernel::INTERVALS as u32,
                pairs as u32,
            ],
            mode: [
                (!lattice.column) as u32,
                kernel.gpu_id(),
                interpolant.gpu_id(),
                0,
            ],
            budget: PASS_BUDGET,
        };
        // 1. Bricks per particle, scanned into offsets; the total sizes the
        // pairs. Too many pairs: bricks twice as large, and again.
        let mut grow = 1;
        let mut build_ms = 0.0;
        let (bricks, pairs) = loop {
            let bricks = Bricks::for_lattice(set, lattice, grow);
            let push = push_for(&bricks, 0);
            let mut timer = GpuTimer::new(ctx, 4)?;
            ctx.submit_and_wait("lattice binning count", |cmd| {
                timer.begin(cmd);
                timer.mark(cmd, "start");
                if n > 0 {
                    self.count.dispatch(
                        cmd,
                        &[&pos_h, &offsets],
                        bytemuck::bytes_of(&push),
                        [self.count.groups_for(n as u32), 1, 1],
                    );
                    ctx.compute_barrier(cmd);
                    let source = CountSource {
                        buffer: &count_buf,
                        index: 0,
                    };
                    self.scan.record(ctx, cmd, &offsets, source, &scan_scratch);
                }
                timer.mark(cmd, "count");
                Ok(())
            })?;
            build_ms += stage_ms(&timer.read()?, "count");
            let pairs = if n > 0 {
                ctx.read_pod::<u32>(&scan_scratch.control, 1)?[0] as u64
            } else {
                0
            };
            if pairs <= MAX_PAIRS {
                break (bricks, pairs);
            }
            if bricks.total() == 1 || grow >= 1 << 12 {
                return Err(Error::Unsupported(format!(
                    "{pairs} (brick, particle) pairs even in {} bricks, more than {MAX_PAIRS}; use fewer points or --method reference",
                    bricks.total()
                )));
            }
            grow *= 2;
        };
        let push = push_for(&bricks, pairs);
        let cap = pairs.max(1);
        let keys = held(ctx.storage_buffer("lattice pair bricks", cap * 4)?);
        let order = held(
            ctx.storage_buffer("lattice pair particles", cap * 4)?
                .with_texel_format(vk::Format::R32_UINT)?,
        );
        let total = bricks.total();
        let brick_start = held(ctx.storage_buffer("lattice brick list starts", total as u64 * 4)?);
        let brick_end = held(ctx.storage_buffer("lattice brick list ends", total as u64 * 4)?);
        let pair_count =
            held(ctx.upload_buffer("lattice pair count", bytemuck::bytes_of(&(pairs as u32)))?);
        let sort_scratch = SortScratch::new(ctx, "lattice pairs", cap as u32)?;
        memory.set(memory.get() + sort_scratch.bytes());
        // Per step of the column table: its start and its rise (gather.comp's
        // column_shape reads one texel per test).
        let table_values: Vec<[f32; 2]> = if lattice.column {
            let t = ColumnKernel::new(kernel).table_f32();
            t.windows(2).map(|w| [w[0], w[1] - w[0]]).collect()
        } else {
            vec![[0.0; 2]; ColumnKernel::INTERVALS]
        };
        let table = held(
            ctx.upload_buffer(
                "lattice column kernel table (start, rise per step)",
                bytemuck::cast_slice(&table_values),
            )?
            .with_texel_format(vk::Format::R32G32_SFLOAT)?,
        );
        let out = held(ctx.storage_buffer("lattice sums", points * 8)?);
        let state = held(ctx.storage_buffer("lattice gather state", points * 4)?);
        let unfinished =
            held(ctx.storage_buffer("lattice unfinished points per pass", MAX_PASSES as u64 * 4)?);
        let block = lattice.block();
        let groups = [0, 1, 2].map(|a| lattice.dims[a].div_ceil(block[a]));
        let block_count = groups[0] * groups[1] * groups[2];
        let block_list =
            held(ctx.storage_buffer("lattice blocks to sample", block_count as u64 * 4)?);
        let dispatch = held(ctx.storage_buffer("lattice gather dispatch", 16)?);
        let pass_args =
            held(ctx.storage_buffer("lattice gather dispatch per pass", MAX_PASSES as u64 * 16)?);
        // Finite positions and factors (and a column table that ends in
        // exactly 0) let a missed point add 0 * shape(1) with no select
        // (gather.comp).
        let finite = inputs_finite
            && table_values
                .last()
                .map_or(true, |[start, rise]| start + rise == 0.0);
        let layered = (lattice.dims[2] > 1) as u32;
        let gather = self.gather(ctx, [push.mode[0], push.mode[1], finite as u32, layered])?;
        let gather_buffers = [
            &brick_start,
            &brick_end,
            &order,
            &pos_h,
            &factors,
            &table,
            &out,
            &state,
            &unfinished,
            &block_list,
            &dispatch,
        ];
        let record_passes = |cmd: vk::CommandBuffer, first: u32, count: u32| {
            for pass in first..first + count {
                let mut push = push;
                push.mode[3] = pass;
                // Pass 0 launches every listed block; a later one, those
                // lattice/pass_args gives it.
                let (args, offset) = if pass == 0 {
                    (&dispatch, 0)
                } else {
                    self.pass_args.dispatch(
                        cmd,
                        &[&dispatch, &unfinished, &pass_args],
                        bytemuck::bytes_of(&pass),
                        [1, 1, 1],
                    );
                    ctx.compute_barrier(cmd);
                    (&pass_args, pass as u64 * 16)
                };
                gather.dispatch_indirect(
                    cmd,
                    &gather_buffers,
                    bytemuck::bytes_of(&push),
                    args,
                    offset,
                );
                ctx.compute_barrier(cmd);
            }
        };
        // 2. The pairs, sorted by brick, each brick's list; then the gathers.
        let mut timer = GpuTimer::new(ctx, 8)?;
        ctx.submit_and_wait("lattice sampling", |cmd| {
            ctx.cmd_fill(cmd, &unfinished, 0);
            ctx.cmd_fill(cmd, &brick_start, 0);
            ctx.cmd_fill(cmd, &brick_end, 0);
            // Points of blocks that are never launched keep (0, 0): no coverage.
            ctx.cmd_fill(cmd, &out, 0);
            ctx.cmd_write_u32(cmd, &dispatch, 0, &[0, 1, 1, 0]);
            ctx.compute_barrier(cmd);
            timer.begin(cmd);
            timer.mark(cmd, "start");
            if pairs > 0 {
                self.pairs.dispatch(
                    cmd,
                    &[&pos_h, &offsets, &keys, &order],
                    bytemuck::bytes_of(&push),
                    [self.pairs.groups_for(n as u32), 1, 1],
                );
                ctx.compute_barrier(cmd);
                let source = CountSource {
                    buffer: &pair_count,
                    index: 0,
                };
                let key_bits = 32 - total.saturating_sub(1).leading_zeros();
                self.sort
                    .record(ctx, cmd, &keys, &order, source, key_bits, &sort_scratch);
                self.ranges.dispatch(
                    cmd,
                    &[&keys, &brick_start, &brick_end],
                    bytemuck::bytes_of(&[pairs as u32, total]),
                    [self.ranges.groups_for(pairs as u32), 1, 1],
                );
                ctx.compute_barrier(cmd);
                self.blocks.dispatch(
                    cmd,
                    &[&brick_start, &brick_end, &dispatch, &block_list],
                    bytemuck::bytes_of(&push),
                    [self.blocks.groups_for(block_count), 1, 1],
                );
                ctx.compute_barrier(cmd);
                self.dispatch.dispatch(cmd, &[&dispatch], &[], [1, 1, 1]);
                ctx.compute_barrier(cmd);
            }
            timer.mark(cmd, "build");
            record_passes(cmd, 0, 1);
            timer.mark(cmd, "cast");
            Ok(())
        })?;
        let marks = timer.read()?;
        build_ms += stage_ms(&marks, "build");
        // GpuTimer::read gives each mark the time since the one before.
        let cast_ms = stage_ms(&marks, "cast");
        let mut later_cast_ms = 0.0;
        let passes = finish_passes(
            &format!("lattice: the gathers at {points} points"),
            "use --method reference",
            1,
            PASSES_PER_SUBMIT,
            MAX_PASSES,
            |pass| Ok(ctx.read_pod::<u32>(&unfinished, pass as usize + 1)?[pass as usize]),
            |first| {
                // Later submissions' passes count in the cast too.
                let mut timer = GpuTimer::new(ctx, 4)?;
                ctx.submit_and_wait("lattice sampling passes", |cmd| {
                    timer.begin(cmd);
                    timer.mark(cmd, "start");
                    record_passes(cmd, first, PASSES_PER_SUBMIT);
                    timer.mark(cmd, "cast");
                    Ok(())
                })?;
                later_cast_ms += stage_ms(&timer.read()?, "cast");
                Ok(())
            },
        )?;
        let cast_ms = cast_ms + later_cast_ms;
        let sums = ctx.read_pod::<[f32; 2]>(&out, points as usize)?;
        Ok((
            sums,
            LatticeTimes {
                build_ms,
                cast_ms,
                passes,
                pairs,
                bricks: Some(bricks),
                memory_bytes: memory.get(),
            },
        ))
    }
}
