//! Column projections (`topocast project`, SPLASH's default view, sarracen's
//! `interpolate_3d_proj`): at each pixel centre of a view along a coordinate
//! axis, `sum_i w_i q_i Y_i(r_perp)` and `sum_i w_i Y_i`, where `Y` is the
//! kernel integrated exactly along the line of sight
//! ([`ColumnKernel`]). The f64 twin
//! [`project_reference`] scatters each particle over the pixels its support
//! covers; the GPU path [`ColumnProjector`] samples a column lattice through
//! the bricked sampler of [`crate::render::lattice`].

use crate::data::field::{ColumnKernel, Kernel};
use crate::data::particles::ParticleSet;
use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::render::lattice::{Lattice, LatticeSampler, LatticeTimes};

pub use crate::render::lattice::Axis;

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

/// The pixel centres of a projection as a lattice integrating along its axis.
pub fn column_lattice(view: &ProjectionView) -> Lattice {
    Lattice {
        column: true,
        ..Lattice::plane(view.axis, 0.0, view.window, view.width, view.height)
    }
}

/// The GPU path of projections: a column lattice through the bricked
/// sampler ([`LatticeSampler`]), whose pipelines it holds.
pub struct ColumnProjector {
    sampler: LatticeSampler,
}

impl ColumnProjector {
    /// Creates the sampler's pipelines.
    pub fn new(ctx: &Context) -> Result<Self> {
        Ok(ColumnProjector {
            sampler: LatticeSampler::new(ctx)?,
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
    ) -> Result<(Vec<[f32; 2]>, LatticeTimes)> {
        self.sampler.sample(
            ctx,
            set,
            &inputs.q,
            &inputs.w,
            kernel,
            crate::Interpolant::Shepard,
            &column_lattice(view),
        )
    }
}
