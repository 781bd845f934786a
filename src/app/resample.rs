//! `topocast slice` and `topocast grid`: eq. (1) on a plane's pixel centres
//! or a box's cell centres, NaN where no support covers the point. The
//! points go through the same sampling paths as `topocast sample`: the
//! octree's influence cache on the GPU (`tc`), the uniform grid (`basic`) or
//! the f64 reference, which is the twin the tests compare against.

use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::render::basic::BasicRenderer;
use crate::render::reference::ReferenceField;
use crate::{Interpolant, Kernel, ParticleSet};
use std::time::Instant;

pub use crate::render::lattice::Axis;

/// Which sampling path evaluates the points.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Sampler {
    /// GPU, the lattice binned into bricks, each brick's particles read by
    /// subgroup rounds (slices and grids; `render::lattice`).
    Bricks,
    /// GPU, through the octree's influence cache (full detail, no LOD).
    Tc,
    /// GPU, uniform-grid gather.
    Basic,
    /// CPU, f64, exact.
    Reference,
}

/// The window `[xmin, xmax, ymin, ymax]` of a slice or projection along
/// `axis`: the particles' supports' extent on the two image axes, widened
/// on one of them so that `width x height` pixels are square.
pub fn default_window(set: &ParticleSet, axis: Axis, width: u32, height: u32) -> [f64; 4] {
    let (lo, hi) = set.support_bounds();
    let (u, v) = axis.image_axes();
    let (mut x0, mut x1, mut y0, mut y1) = (lo[u] as f64, hi[u] as f64, lo[v] as f64, hi[v] as f64);
    let (dx, dy) = ((x1 - x0) / width as f64, (y1 - y0) / height as f64);
    if dx > dy {
        let grow = 0.5 * (dx * height as f64 - (y1 - y0));
        y0 -= grow;
        y1 += grow;
    } else {
        let grow = 0.5 * (dy * width as f64 - (x1 - x0));
        x0 -= grow;
        x1 += grow;
    }
    [x0, x1, y0, y1]
}

/// The pixel centres of a slice at `axis = at`: pixel (i, j), row j = 0 at
/// ymin, is `(xmin + (i + 0.5) dx, ymin + (j + 0.5) dy)` on the image axes.
pub fn slice_points(
    axis: Axis,
    at: f64,
    window: [f64; 4],
    width: u32,
    height: u32,
) -> Vec<[f32; 3]> {
    let (u, v) = axis.image_axes();
    let dx = (window[1] - window[0]) / width as f64;
    let dy = (window[3] - window[2]) / height as f64;
    let mut out = Vec::with_capacity(width as usize * height as usize);
    for j in 0..height {
        for i in 0..width {
            let mut p = [0f32; 3];
            p[axis.index()] = at as f32;
            p[u] = (window[0] + (i as f64 + 0.5) * dx) as f32;
            p[v] = (window[2] + (j as f64 + 0.5) * dy) as f32;
            out.push(p);
        }
    }
    out
}

/// The cell centres of `size` cells in `bounds` `[x0, x1, y0, y1, z0, z1]`,
/// in C order with i along x: index `(k * ny + j) * nx + i`.
pub fn grid_points(bounds: [f64; 6], size: [u32; 3]) -> Vec<[f32; 3]> {
    let d = [0, 1, 2].map(|a| (bounds[2 * a + 1] - bounds[2 * a]) / size[a] as f64);
    let mut out = Vec::with_capacity(size.iter().map(|s| *s as usize).product());
    for k in 0..size[2] {
        for j in 0..size[1] {
            for i in 0..size[0] {
                let c = [i, j, k];
                out.push([0, 1, 2].map(|a| (bounds[2 * a] + (c[a] as f64 + 0.5) * d[a]) as f32));
            }
        }
    }
    out
}

/// What evaluating the points cost and found.
pub struct Sampled {
    /// The field at each point, `None` where no support covers it (f64:
    /// the reference's own precision; `sample` prints it).
    pub field: Vec<Option<f64>>,
    /// Milliseconds (wall clock) of the structure's build (octree, grid; 0
    /// for the reference) and of the sampling.
    pub build_ms: f64,
    /// See `build_ms`.
    pub cast_ms: f64,
    /// The device, or "cpu (f64 reference)".
    pub device: String,
    /// GPU bytes the method held (0 for the reference).
    pub memory_bytes: u64,
    /// How `build_ms` and `cast_ms` were measured.
    pub timing_source: &'static str,
}

impl Sampled {
    /// The field as float32, NaN where no support covers a point (what
    /// `slice` and `grid` write).
    pub fn values(&self) -> Vec<f32> {
        self.field
            .iter()
            .map(|v| v.map_or(f32::NAN, |v| v as f32))
            .collect()
    }
}

/// `ctx`, or a context of its own kept in `own`.
fn context_or_own<'a>(
    ctx: Option<&'a Context>,
    own: &'a mut Option<Context>,
) -> Result<&'a Context> {
    match ctx {
        Some(c) => Ok(c),
        None => Ok(own.insert(Context::new()?)),
    }
}

/// tc's points of a set too large for one octree: the set split into k-d
/// chunks ([`crate::octree::split::Decomposition`]), each point sampled
/// through the octree of the chunk that holds it (its members reach every
/// point inside it). Returns the sums, build and sample ms (wall clock) and
/// the largest chunk's memory. A chunk that does not fit doubles the
/// chunks, at most twice.
#[allow(clippy::too_many_arguments)]
fn sample_split(
    ctx: &Context,
    pipelines: &crate::octree::OctreePipelines,
    set: &ParticleSet,
    values: &[f32],
    points: &[[f32; 3]],
    kernel: Kernel,
    interpolant: Interpolant,
    max_depth: u32,
    chunks: usize,
) -> Result<(Vec<[f32; 2]>, f64, f64, u64)> {
    let mut chunks = chunks;
    let mut last_error = None;
    'attempt: for _ in 0..3 {
        let d = crate::octree::split::Decomposition::new(set, chunks);
        let mut at: Vec<Vec<usize>> = vec![Vec::new(); chunks];
        for (i, p) in points.iter().enumerate() {
            at[d.owner(*p)].push(i);
        }
        let mut sums = vec![[0f32; 2]; points.len()];
        let (mut build_ms, mut cast_ms, mut memory) = (0.0, 0.0, 0u64);
        for (c, mine) in at.iter().enumerate() {
            if mine.is_empty() {
                continue;
            }
            let (part, part_values) = d.chunk(set, values, c);
            if part.is_empty() {
                continue; // no support reaches these points
            }
            let start = Instant::now();
            let built =
                match crate::octree::build_for(ctx, pipelines, &part, &part_values, max_depth) {
                    Ok(b) => b,
                    Err(e) => {
                        last_error = Some(e);
                        chunks *= 2;
                        continue 'attempt;
                    }
                };
            build_ms += start.elapsed().as_secs_f64() * 1e3;
            memory = memory.max(built.tree.bytes() + built.particles.bytes());
            let pts: Vec<[f32; 3]> = mine.iter().map(|&i| points[i]).collect();
            let start = Instant::now();
            let got = pipelines.sample(
                ctx,
                &built.particles,
                &built.tree,
                &pts,
                kernel,
                interpolant,
            )?;
            cast_ms += start.elapsed().as_secs_f64() * 1e3;
            for (&i, s) in mine.iter().zip(got) {
                sums[i] = s;
            }
        }
        return Ok((sums, build_ms, cast_ms, memory));
    }
    Err(last_error.unwrap_or_else(|| Error::Unsupported("the split sampling failed".into())))
}

/// Eq. (1) of `values` at every point, through `sampler`, on `ctx` (or a
/// context of its own for the GPU samplers).
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    sampler: Sampler,
    ctx: Option<&Context>,
    set: &ParticleSet,
    values: &[f32],
    points: &[[f32; 3]],
    kernel: Kernel,
    interpolant: Interpolant,
    max_depth: u32,
) -> Result<Sampled> {
    if interpolant == Interpolant::Sph && set.volumes().is_none() {
        return Err(Error::Invalid(
            "the SPH interpolant needs 'mass' and 'density' fields".into(),
        ));
    }
    let field_of = |sums: &[[f32; 2]]| -> Vec<Option<f64>> {
        sums.iter()
            .map(|s| crate::data::field::FieldSum::from_gpu(*s).value(interpolant))
            .collect()
    };
    match sampler {
        Sampler::Bricks => Err(Error::Invalid(
            "--method bricks samples the lattices of slice and grid; use --method tc for points"
                .into(),
        )),
        Sampler::Reference => {
            let start = Instant::now();
            let f = ReferenceField::new(set, values, kernel, interpolant);
            let build_ms = start.elapsed().as_secs_f64() * 1e3;
            let start = Instant::now();
            let out = points
                .iter()
                .map(|p| f.value(glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)))
                .collect();
            Ok(Sampled {
                field: out,
                build_ms,
                cast_ms: start.elapsed().as_secs_f64() * 1e3,
                device: "cpu (f64 reference)".into(),
                memory_bytes: 0,
                timing_source: "wall clock",
            })
        }
        Sampler::Tc => {
            let mut own = None;
            let ctx = context_or_own(ctx, &mut own)?;
            let pipelines = crate::octree::OctreePipelines::new(ctx)?;
            let chunks = crate::octree::chunks_for(ctx, set.len(), max_depth);
            if chunks > 1 {
                let (sums, build_ms, cast_ms, memory_bytes) = sample_split(
                    ctx,
                    &pipelines,
                    set,
                    values,
                    points,
                    kernel,
                    interpolant,
                    max_depth,
                    chunks,
                )?;
                return Ok(Sampled {
                    field: field_of(&sums),
                    build_ms,
                    cast_ms,
                    device: ctx.info().name.clone(),
                    memory_bytes,
                    timing_source: "wall clock",
                });
            }
            let start = Instant::now();
            let built = crate::octree::build_for(ctx, &pipelines, set, values, max_depth)?;
            let build_ms = start.elapsed().as_secs_f64() * 1e3;
            let start = Instant::now();
            let sums = pipelines.sample(
                ctx,
                &built.particles,
                &built.tree,
                points,
                kernel,
                interpolant,
            )?;
            Ok(Sampled {
                field: field_of(&sums),
                build_ms,
                cast_ms: start.elapsed().as_secs_f64() * 1e3,
                device: ctx.info().name.clone(),
                memory_bytes: built.tree.bytes() + built.particles.bytes(),
                timing_source: "wall clock",
            })
        }
        Sampler::Basic => {
            let mut own = None;
            let ctx = context_or_own(ctx, &mut own)?;
            let start = Instant::now();
            let sums =
                BasicRenderer::new(ctx)?.sample(ctx, set, values, points, kernel, interpolant)?;
            Ok(Sampled {
                field: field_of(&sums),
                build_ms: 0.0,
                cast_ms: start.elapsed().as_secs_f64() * 1e3,
                device: ctx.info().name.clone(),
                memory_bytes: ctx.memory_in_use(),
                timing_source: "wall clock",
            })
        }
    }
}

/// As [`evaluate`] at the points of `lattice` (`slice_points`' and
/// `grid_points`' layout): [`Sampler::Bricks`] samples the lattice itself,
/// the others its points.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_lattice(
    sampler: Sampler,
    ctx: Option<&Context>,
    set: &ParticleSet,
    values: &[f32],
    lattice: &crate::render::lattice::Lattice,
    points: &[[f32; 3]],
    kernel: Kernel,
    interpolant: Interpolant,
    max_depth: u32,
) -> Result<Sampled> {
    if sampler != Sampler::Bricks {
        return evaluate(
            sampler,
            ctx,
            set,
            values,
            points,
            kernel,
            interpolant,
            max_depth,
        );
    }
    let volumes = match interpolant {
        Interpolant::Sph => set.volumes().ok_or_else(|| {
            Error::Invalid("the SPH interpolant needs 'mass' and 'density' fields".into())
        })?,
        Interpolant::Shepard => vec![1.0; set.len()],
    };
    let mut own = None;
    let ctx = context_or_own(ctx, &mut own)?;
    let sampler = crate::render::lattice::LatticeSampler::new(ctx)?;
    let (sums, times) = sampler.sample(ctx, set, values, &volumes, kernel, interpolant, lattice)?;
    Ok(Sampled {
        field: sums
            .iter()
            .map(|s| crate::data::field::FieldSum::from_gpu(*s).value(interpolant))
            .collect(),
        build_ms: times.build_ms,
        cast_ms: times.cast_ms,
        device: ctx.info().name.clone(),
        memory_bytes: times.memory_bytes,
        timing_source: "vulkan timestamps",
    })
}

/// VTK XML ImageData (ParaView reads it): one float32 point array named
/// `name`, points at the cell centres of `size` cells in `bounds`.
pub fn vti(name: &str, bounds: [f64; 6], size: [u32; 3], values: &[f32]) -> String {
    let d = [0, 1, 2].map(|a| (bounds[2 * a + 1] - bounds[2 * a]) / size[a] as f64);
    let origin = [0, 1, 2].map(|a| bounds[2 * a] + 0.5 * d[a]);
    let extent = format!("0 {} 0 {} 0 {}", size[0] - 1, size[1] - 1, size[2] - 1);
    let mut s = String::with_capacity(values.len() * 14 + 512);
    s += "<?xml version=\"1.0\"?>\n<VTKFile type=\"ImageData\" version=\"1.0\" byte_order=\"LittleEndian\">\n";
    s += &format!(
        "  <ImageData WholeExtent=\"{extent}\" Origin=\"{} {} {}\" Spacing=\"{} {} {}\">\n",
        origin[0], origin[1], origin[2], d[0], d[1], d[2]
    );
    s += &format!("    <Piece Extent=\"{extent}\">\n      <PointData Scalars=\"{name}\">\n");
    s += &format!("        <DataArray type=\"Float32\" Name=\"{name}\" format=\"ascii\">\n");
    for row in values.chunks(size[0] as usize) {
        s += "          ";
        for v in row {
            s += &format!("{v} ");
        }
        s += "\n";
    }
    s += "        </DataArray>\n      </PointData>\n    </Piece>\n  </ImageData>\n</VTKFile>\n";
    s
}
