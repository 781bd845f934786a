//! Column projections (`topocast project`, SPLASH's default view, sarracen's
//! `interpolate_3d_proj`): at each pixel centre of a view along a coordinate
//! axis, `sum_i w_i q_i Y_i(r_perp)` and `sum_i w_i Y_i`, where `Y` is the
//! kernel integrated exactly along the line of sight
//! ([`ColumnKernel`](crate::data::field::ColumnKernel)). The f64 twin
//! [`project_reference`] scatters each particle over the pixels its support
//! covers; the GPU path [`ColumnProjector`] bins the particles into tiles of
//! pixels and gathers each pixel's tile list (`glsl/field/project_*.comp`).

use crate::data::field::{ColumnKernel, Kernel};
use crate::data::particles::ParticleSet;
use crate::error::{Error, Result};
use crate::gpu::scan::{CountSource, Scan, ScanScratch};
use crate::gpu::sort::{RadixSort, SortScratch};
use crate::gpu::{Buffer, ComputeStage, Context, GpuTimer};
use crate::render::{finish_passes, MAX_PASSES, PASS_BUDGET};
use ash::vk;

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

/// The per-particle weight `w_i` of a projection (`--weights`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Weights {
    /// `m_i / rho_i` (needs mass and density).
    Sph,
    /// 1 for every particle.
    Unit,
}

/// The view of a projection: the axis, the window `[xmin, xmax, ymin, ymax]`
/// on the image axes and the pixels. Pixel (i, j), row j = 0 at ymin, is
/// centred at `(xmin + (i + 0.5) dx, ymin + (j + 0.5) dy)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProjectionView {
    /// The line of sight.
    pub axis: Axis,
    /// `[xmin, xmax, ymin, ymax]` on the image axes.
    pub window: [f64; 4],
    /// Pixels across.
    pub width: u32,
    /// Pixels up.
    pub height: u32,
}

/// What a projection sums per particle: `q_i` and `w_i`.
pub struct ColumnInputs {
    /// The projected quantity.
    pub q: Vec<f32>,
    /// The weight.
    pub w: Vec<f32>,
}

impl ColumnInputs {
    /// `q` is `field`, or without one the density (the surface density
    /// `sum m_i Y_i` with SPH weights), or 1 with unit weights; `w` follows
    /// `weights`.
    pub fn new(set: &ParticleSet, field: Option<&[f32]>, weights: Weights) -> Result<Self> {
        let w = match weights {
            Weights::Sph => set.volumes().ok_or_else(|| {
                Error::Invalid(
                    "--weights sph needs 'mass' and 'density' fields; use --weights unit".into(),
                )
            })?,
            Weights::Unit => vec![1.0; set.len()],
        };
        let q = match (field, weights) {
            (Some(f), _) => f.to_vec(),
            (None, Weights::Sph) => set
                .density()
                .map(|d| d.to_vec())
                .ok_or_else(|| Error::Invalid("no 'density' field".into()))?,
            (None, Weights::Unit) => vec![1.0; set.len()],
        };
        Ok(ColumnInputs { q, w })
    }
}

/// The two sums per pixel, row by row from ymin.
#[derive(Clone, Debug, Default)]
pub struct ColumnSums {
    /// `sum_i w_i q_i Y_i`.
    pub numerator: Vec<f64>,
    /// `sum_i w_i Y_i`: zero exactly where no support covers the pixel's line.
    pub denominator: Vec<f64>,
}

impl ColumnSums {
    /// From the GPU's (numerator, denominator) pairs.
    pub fn from_gpu(sums: &[[f32; 2]]) -> Self {
        ColumnSums {
            numerator: sums.iter().map(|s| s[0] as f64).collect(),
            denominator: sums.iter().map(|s| s[1] as f64).collect(),
        }
    }

    /// The image: `normalize` divides by the weight sum (NaN where no
    /// support covers the line), otherwise the column integral (0 there).
    pub fn values(&self, normalize: bool) -> Vec<f32> {
        self.numerator
            .iter()
            .zip(&self.denominator)
            .map(|(n, d)| {
                if !normalize {
                    *n as f32
                } else if *d > 0.0 {
                    (n / d) as f32
                } else {
                    f32::NAN
                }
            })
            .collect()
    }

    /// Pixels whose line meets some support.
    pub fn covered(&self) -> usize {
        self.denominator.iter().filter(|d| **d > 0.0).count()
    }
}

/// The f64 twin: each particle adds `w q Y` and `w Y` to every pixel whose
/// centre lies within its support, in particle order.
pub fn project_reference(
    set: &ParticleSet,
    inputs: &ColumnInputs,
    kernel: Kernel,
    view: &ProjectionView,
) -> ColumnSums {
    let column = ColumnKernel::new(kernel);
    let (w, h) = (view.width as usize, view.height as usize);
    let (u, v) = view.axis.image_axes();
    let [x0, x1, y0, y1] = view.window;
    let (dx, dy) = ((x1 - x0) / w as f64, (y1 - y0) / h as f64);
    let mut out = ColumnSums {
        numerator: vec![0.0; w * h],
        denominator: vec![0.0; w * h],
    };
    // Pixel centre c = x0 + (i + 0.5) dx lies within [p - r, p + r] for i in this range.
    let span = |p: f64, r: f64, o: f64, d: f64, n: usize| -> (usize, usize) {
        let lo = ((p - r - o) / d - 0.5).ceil().max(0.0);
        let hi = ((p + r - o) / d - 0.5).floor().min(n as f64 - 1.0);
        if hi < lo {
            (1, 0)
        } else {
            (lo as usize, hi as usize)
        }
    };
    for (k, pos) in set.positions.iter().enumerate() {
        let r = set.support[k] as f64;
        if !(r > 0.0) {
            continue;
        }
        let (pu, pv) = (pos[u] as f64, pos[v] as f64);
        let (i0, i1) = span(pu, r, x0, dx, w);
        let (j0, j1) = span(pv, r, y0, dy, h);
        let wk = inputs.w[k] as f64;
        let wq = wk * inputs.q[k] as f64;
        for j in j0..=j1 {
            let cy = y0 + (j as f64 + 0.5) * dy - pv;
            for i in i0..=i1 {
                let cx = x0 + (i as f64 + 0.5) * dx - pu;
                let y = column.weight(cx * cx + cy * cy, r);
                if y > 0.0 {
                    out.numerator[j * w + i] += wq * y;
                    out.denominator[j * w + i] += wk * y;
                }
            }
        }
    }
    out
}

/// What a GPU projection cost.
#[derive(Clone, Debug, Default)]
pub struct ProjectionTimes {
    /// Milliseconds (GPU timestamps) of the binning (tile rectangles, scan,
    /// pairs, sort, lists) and of the gathers' first submission; later
    /// resumed passes are not in it.
    pub build_ms: f64,
    /// See `build_ms`.
    pub cast_ms: f64,
    /// Passes the gathers took.
    pub passes: u32,
    /// (particle, tile) pairs the lists hold.
    pub pairs: u64,
    /// The tile edge in pixels.
    pub tile: u32,
    /// GPU bytes held.
    pub memory_bytes: u64,
}

/// The tiles of a projection's image: square, a multiple of 8 pixels (one
/// 8x8 workgroup lies in one tile), about as large as the median support's
/// radius in pixels, so that a particle's rectangle covers about 3 x 3
/// tiles and a tile's list holds about 2-3 times the pairs its pixels use;
/// at most 128 x 128 of them (bounds each particle's loop over its tiles).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TileGrid {
    /// Tile edge in pixels.
    pub tile: u32,
    /// Tiles across.
    pub tiles_x: u32,
    /// Tiles up.
    pub tiles_y: u32,
}

impl TileGrid {
    /// The tiles for `set` seen through `view`.
    pub fn for_view(set: &ParticleSet, view: &ProjectionView) -> Self {
        let dx = (view.window[1] - view.window[0]) / view.width as f64;
        let mut h: Vec<f32> = set.support.iter().copied().filter(|h| *h > 0.0).collect();
        let median = if h.is_empty() {
            0.0
        } else {
            let mid = h.len() / 2;
            *h.select_nth_unstable_by(mid, f32::total_cmp).1 as f64
        };
        let radius_px = if dx > 0.0 { median / dx } else { 0.0 };
        let by_size = (radius_px / 8.0).round().max(1.0) as u32 * 8;
        let longest = view.width.max(view.height);
        let at_least = longest.div_ceil(128).div_ceil(8) * 8;
        let tile = by_size.max(at_least).min(longest.next_multiple_of(8));
        TileGrid {
            tile,
            tiles_x: view.width.div_ceil(tile),
            tiles_y: view.height.div_ceil(tile),
        }
    }

    /// Tiles in all.
    pub fn count(&self) -> u32 {
        self.tiles_x * self.tiles_y
    }
}

/// The GPU path: each particle is binned into the tiles of pixels its
/// support may cover (`field/project_count`, a scan, `field/project_pairs`,
/// a stable radix sort of the (tile, particle) pairs by tile and the grid's
/// `grid/cell_ranges` for each tile's list), then every pixel sums its
/// tile's list (`field/project_tiled`).
pub struct ColumnProjector {
    count: ComputeStage,
    pairs: ComputeStage,
    ranges: ComputeStage,
    gather: ComputeStage,
    scan: Scan,
    sort: RadixSort,
}

const PASSES_PER_SUBMIT: u32 = 8;

/// The push constants of glsl/field/project_common.glsl.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct ProjectPush {
    window: [f32; 4],
    count: u32,
    width: u32,
    height: u32,
    tile: u32,
    tiles_x: u32,
    tiles_y: u32,
    intervals: u32,
    pass: u32,
    budget: u32,
    pairs: u32,
}

impl ColumnProjector {
    /// Creates the binning's and the gather's pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(ColumnProjector {
            count: ComputeStage::new(ctx, "field/project_count", &[])?,
            pairs: ComputeStage::new(ctx, "field/project_pairs", &[])?,
            ranges: ComputeStage::new(ctx, "grid/cell_ranges", &[])?,
            gather: ComputeStage::new(ctx, "field/project_tiled", &[])?,
            scan: Scan::new(ctx)?,
            sort: RadixSort::new(ctx)?,
        })
    }

    /// The two sums at every pixel of `view`, as (numerator, denominator).
    pub fn project(
        &self,
        ctx: &Context,
        set: &ParticleSet,
        inputs: &ColumnInputs,
        kernel: Kernel,
        view: &ProjectionView,
    ) -> Result<(Vec<[f32; 2]>, ProjectionTimes)> {
        let pixels = view.width as u64 * view.height as u64;
        if pixels == 0 || pixels > u32::MAX as u64 / 2 {
            return Err(Error::Invalid(format!(
                "a projection of {}x{} pixels",
                view.width, view.height
            )));
        }
        let n = set.len();
        if inputs.q.len() != n || inputs.w.len() != n {
            return Err(Error::Invalid(
                "one q and one w per particle are needed".into(),
            ));
        }
        let (u, v) = view.axis.image_axes();
        let pos_h: Vec<[f32; 4]> = set
            .positions
            .iter()
            .zip(&set.support)
            .zip(&inputs.w)
            .map(|((p, h), w)| [p[u], p[v], *w, *h])
            .collect();
        let tiles = TileGrid::for_view(set, view);
        let mut push = ProjectPush {
            window: view.window.map(|x| x as f32),
            count: n as u32,
            width: view.width,
            height: view.height,
            tile: tiles.tile,
            tiles_x: tiles.tiles_x,
            tiles_y: tiles.tiles_y,
            intervals: ColumnKernel::INTERVALS as u32,
            pass: 0,
            budget: PASS_BUDGET,
            pairs: 0,
        };
        let mut timer = GpuTimer::new(ctx, 8)?;
        let memory = std::cell::Cell::new(0u64);
        let held = |b: Buffer| {
            memory.set(memory.get() + b.size());
            b
        };
        let pos_h =
            held(ctx.upload_buffer("projection (u, v, w, h)", bytemuck::cast_slice(&pos_h))?);
        let q = held(ctx.upload_buffer("projection q", bytemuck::cast_slice(&inputs.q))?);
        let w = held(ctx.upload_buffer("projection w", bytemuck::cast_slice(&inputs.w))?);
        let offsets =
            held(ctx.storage_buffer("projection tiles per particle", n.max(1) as u64 * 4)?);
        let count =
            held(ctx.upload_buffer("projection particle count", bytemuck::bytes_of(&(n as u32)))?);
        let scan_scratch = ScanScratch::new(ctx, "projection", n.max(1) as u32)?;
        memory.set(memory.get() + scan_scratch.bytes());
        // 1. Tiles per particle, scanned into offsets; the total sizes the pairs.
        ctx.submit_and_wait("projection binning count", |cmd| {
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
                self.scan.record(
                    ctx,
                    cmd,
                    &offsets,
                    CountSource {
                        buffer: &count,
                        index: 0,
                    },
                    &scan_scratch,
                );
            }
            timer.mark(cmd, "count");
            Ok(())
        })?;
        let count_ms = mark_ms(&timer.read()?, "count");
        let pairs = if n > 0 {
            ctx.read_pod::<u32>(&scan_scratch.control, 1)?[0] as u64
        } else {
            0
        };
        if pairs > (MAX_PAIRS as u64) {
            return Err(Error::Unsupported(format!(
                "project: {pairs} (particle, tile) pairs, more than {MAX_PAIRS}; use fewer pixels or --method reference"
            )));
        }
        push.pairs = pairs as u32;
        let cap = pairs.max(1);
        let keys = held(ctx.storage_buffer("projection pair tiles", cap * 4)?);
        let order = held(ctx.storage_buffer("projection pair particles", cap * 4)?);
        let sorted_pos_h = held(
            ctx.storage_buffer("projection pairs (u, v, w, h)", cap * 16)?
                .with_texel_format(vk::Format::R32G32B32A32_SFLOAT)?,
        );
        let sorted_q = held(
            ctx.storage_buffer("projection pairs q", cap * 4)?
                .with_texel_format(vk::Format::R32_SFLOAT)?,
        );
        // grid/cell_ranges copies a third quantity per pair; w rides in
        // pos_h.z, so this copy of it is written and not read.
        let sorted_w = held(ctx.storage_buffer("projection pairs w (unread)", cap * 4)?);
        let tile_start =
            held(ctx.storage_buffer("projection tile list starts", tiles.count() as u64 * 4)?);
        let tile_end =
            held(ctx.storage_buffer("projection tile list ends", tiles.count() as u64 * 4)?);
        let pair_count =
            held(ctx.upload_buffer("projection pair count", bytemuck::bytes_of(&(pairs as u32)))?);
        let sort_scratch = SortScratch::new(ctx, "projection pairs", cap as u32)?;
        memory.set(memory.get() + sort_scratch.bytes());
        let table = held(
            ctx.upload_buffer(
                "projection column kernel table",
                bytemuck::cast_slice(&ColumnKernel::new(kernel).table_f32()),
            )?
            .with_texel_format(vk::Format::R32_SFLOAT)?,
        );
        let out = held(ctx.storage_buffer("projection sums", pixels * 8)?);
        let state = held(ctx.storage_buffer("projection gather state", pixels * 4)?);
        let unfinished = held(ctx.storage_buffer(
            "projection unfinished pixels per pass",
            MAX_PASSES as u64 * 4,
        )?);
        let groups = [view.width.div_ceil(8), view.height.div_ceil(8), 1];
        let gather_buffers = [
            &tile_start,
            &tile_end,
            &sorted_pos_h,
            &sorted_q,
            &table,
            &out,
            &state,
            &unfinished,
        ];
        let record_passes = |cmd: vk::CommandBuffer, first: u32| {
            for pass in first..first + PASSES_PER_SUBMIT {
                let push = ProjectPush { pass, ..push };
                self.gather
                    .dispatch(cmd, &gather_buffers, bytemuck::bytes_of(&push), groups);
                ctx.compute_barrier(cmd);
            }
        };
        // 2. The pairs, sorted by tile, each tile's list; then the gathers.
        let mut timer = GpuTimer::new(ctx, 8)?;
        ctx.submit_and_wait("column projection", |cmd| {
            ctx.cmd_fill(cmd, &unfinished, 0);
            ctx.cmd_fill(cmd, &tile_start, 0);
            ctx.cmd_fill(cmd, &tile_end, 0);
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
                self.sort.record(
                    ctx,
                    cmd,
                    &keys,
                    &order,
                    CountSource {
                        buffer: &pair_count,
                        index: 0,
                    },
                    32 - tiles.count().saturating_sub(1).leading_zeros(),
                    &sort_scratch,
                );
                self.ranges.dispatch(
                    cmd,
                    &[
                        &keys,
                        &order,
                        &tile_start,
                        &tile_end,
                        &pos_h,
                        &q,
                        &w,
                        &sorted_pos_h,
                        &sorted_q,
                        &sorted_w,
                    ],
                    bytemuck::bytes_of(&[pairs as u32, tiles.count()]),
                    [self.ranges.groups_for(pairs as u32), 1, 1],
                );
                ctx.compute_barrier(cmd);
            }
            timer.mark(cmd, "build");
            record_passes(cmd, 0);
            timer.mark(cmd, "cast");
            Ok(())
        })?;
        let marks = timer.read()?;
        let build_ms = count_ms + mark_ms(&marks, "build");
        let cast_ms = mark_ms(&marks, "cast") - mark_ms(&marks, "build");
        let passes = finish_passes(
            &format!("project: the gathers at {pixels} pixels"),
            "use --method reference",
            PASSES_PER_SUBMIT,
            PASSES_PER_SUBMIT,
            MAX_PASSES,
            |pass| Ok(ctx.read_pod::<u32>(&unfinished, pass as usize + 1)?[pass as usize]),
            |first| {
                ctx.submit_and_wait("column projection passes", |cmd| {
                    record_passes(cmd, first);
                    Ok(())
                })
            },
        )?;
        let sums = ctx.read_pod::<[f32; 2]>(&out, pixels as usize)?;
        Ok((
            sums,
            ProjectionTimes {
                build_ms,
                cast_ms,
                passes,
                pairs,
                tile: tiles.tile,
                memory_bytes: memory.get(),
            },
        ))
    }
}

/// Most (particle, tile) pairs a projection may bin: 24 bytes each in the
/// sorted copies (16 in the largest buffer), within lavapipe's 128 MiB per
/// storage buffer.
pub const MAX_PAIRS: u32 = 5_000_000;

fn mark_ms(marks: &[(String, f64)], name: &str) -> f64 {
    marks
        .iter()
        .find(|(n, _)| n == name)
        .map_or(0.0, |(_, ms)| *ms)
}
