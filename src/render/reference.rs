//! The `reference` method: eq. (1) evaluated exactly in f64 at every sample,
//! with a uniform-grid neighbour search on the CPU, multithreaded with rayon.
//! It shares the rendering model (`model.rs`) with every GPU method and is
//! the ground truth of every comparison.

use super::model::{crosses, ray_box, ray_opaque, sample_range, view_alignment, Shading};
use super::RenderMode;
use super::{Image, RenderReport, RenderSettings};
use crate::data::field::{FieldSum, Interpolant, Kernel};
use crate::data::particles::ParticleSet;
use crate::error::Result;
use glam::DVec3;
use rayon::prelude::*;

/// Particles binned into cells of edge >= the largest support radius.
pub struct ReferenceField {
    pos: Vec<DVec3>,
    h: Vec<f64>,
    value: Vec<f64>,
    volume: Vec<f64>,
    origin: DVec3,
    cell: f64,
    dims: [i64; 3],
    /// cell_start[c]..cell_start[c + 1] indexes `pos` (particles sorted by cell).
    cell_start: Vec<u32>,
    /// The box of all supports (each position +- h); `None` for no particles.
    pub bounds: Option<(DVec3, DVec3)>,
    /// The kernel W every sum uses.
    pub kernel: Kernel,
    /// How `value` turns the sums into the field.
    pub interpolant: Interpolant,
}

impl ReferenceField {
    /// Bins `particles` (with `field` as the rendered value, volumes m / rho or ones)
    /// into cells no smaller than the largest support, at most about 8 per particle.
    pub fn new(
        particles: &ParticleSet,
        field: &[f32],
        kernel: Kernel,
        interpolant: Interpolant,
    ) -> Self {
        let n = particles.len();
        let volumes = particles.volumes();
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        let mut h_max = 0.0f64;
        for (p, h) in particles.positions.iter().zip(&particles.support) {
            let p = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let h = *h as f64;
            lo = lo.min(p - h);
            hi = hi.max(p + h);
            h_max = h_max.max(h);
        }
        let bounds = (n > 0).then_some((lo, hi));
        let extent = if n > 0 {
            (hi - lo).max(DVec3::ZERO)
        } else {
            DVec3::ZERO
        };
        // Cells no smaller than the largest support, and no more of them than
        // about 8 per particle (larger cells stay correct, only slower).
        let budget = (8 * n).max(4096) as f64;
        let mut cell = h_max.max(extent.max_element() / 1024.0).max(1e-30);
        while (extent.x / cell).ceil().max(1.0)
            * (extent.y / cell).ceil().max(1.0)
            * (extent.z / cell).ceil().max(1.0)
            > budget
        {
            cell *= 1.25;
        }
        let dims = [extent.x, extent.y, extent.z].map(|e| ((e / cell).ceil() as i64).max(1));
        let cell_of = |p: DVec3| -> usize {
            let c =
                [0, 1, 2].map(|a| (((p[a] - lo[a]) / cell).floor() as i64).clamp(0, dims[a] - 1));
            (c[0] + dims[0] * (c[1] + dims[1] * c[2])) as usize
        };
        let total = (dims[0] * dims[1] * dims[2]) as usize;
        let mut counts = vec![0u32; total + 1];
        let raw: Vec<DVec3> = particles
            .positions
            .iter()
            .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
            .collect();
        let cells: Vec<usize> = if n > 0 {
            raw.iter().map(|p| cell_of(*p)).collect()
        } else {
            Vec::new()
        };
        for c in &cells {
            counts[c + 1] += 1;
        }
        for i in 0..total {
            counts[i + 1] += counts[i];
        }
        let mut fill = counts.clone();
        let mut order = vec![0usize; n];
        for (i, c) in cells.iter().enumerate() {
            order[fill[*c] as usize] = i;
            fill[*c] += 1;
        }
        ReferenceField {
            pos: order.iter().map(|i| raw[*i]).collect(),
            h: order.iter().map(|i| particles.support[*i] as f64).collect(),
            value: order.iter().map(|i| field[*i] as f64).collect(),
            volume: order
                .iter()
                .map(|i| volumes.as_ref().map(|v| v[*i] as f64).unwrap_or(1.0))
                .collect(),
            origin: lo,
            cell,
            dims,
            cell_start: counts,
            bounds,
            kernel,
            interpolant,
        }
    }

    /// The sums of eq. (1) at `x`, exact over every particle whose support covers it.
    pub fn sum(&self, x: DVec3) -> FieldSum {
        let mut s = FieldSum::default();
        if self.pos.is_empty() {
            return s;
        }
        let c = [0, 1, 2].map(|a| ((x[a] - self.origin[a]) / self.cell).floor() as i64);
        for dz in -1..=1 {
            let z = c[2] + dz;
            if z < 0 || z >= self.dims[2] {
                continue;
            }
            for dy in -1..=1 {
                let y = c[1] + dy;
                if y < 0 || y >= self.dims[1] {
                    continue;
                }
                for dx in -1..=1 {
                    let xx = c[0] + dx;
                    if xx < 0 || xx >= self.dims[0] {
                        continue;
                    }
                    let cell = (xx + self.dims[0] * (y + self.dims[1] * z)) as usize;
                    for j in self.cell_start[cell] as usize..self.cell_start[cell + 1] as usize {
                        let d2 = (x - self.pos[j]).length_squared();
                        let h = self.h[j];
                        if d2 < h * h {
                            let w = self.kernel.weight(d2.sqrt(), h);
                            let q = self.value[j];
                            s.numerator += match self.interpolant {
                                Interpolant::Shepard => q * w,
                                Interpolant::Sph => self.volume[j] * q * w,
                            };
                            s.denominator += w;
                        }
                    }
                }
            }
        }
        s
    }

    /// The field of eq. (1) at `x`, or `None` where no support covers it.
    pub fn value(&self, x: DVec3) -> Option<f64> {
        self.sum(x).value(self.interpolant)
    }
}

/// The eye-space gradient at sample k of pixel (x, y) (section 6): central
/// differences with the neighbouring pixels' samples k across the view, spaced
/// t * pixel apart, and the backward difference along the ray. A neighbour
/// outside the image or without support counts as the sample's own value.
/// CPU twin of the gradient in glsl/raycast/tc.comp.
#[allow(clippy::too_many_arguments)]
pub fn gradient(
    f: &ReferenceField,
    basis: &crate::data::camera::CameraBasis,
    settings: &RenderSettings,
    x: u32,
    y: u32,
    k: i64,
    value: f64,
    prev: f64,
) -> [f64; 3] {
    let (w, h) = (settings.width, settings.height);
    let step = settings.step as f64;
    let t = k as f64 * step;
    let at = |px: i64, py: i64| -> f64 {
        if px < 0 || py < 0 || px >= w as i64 || py >= h as i64 {
            return value;
        }
        let p = basis.point(px as u32, py as u32, w, h, t);
        f.value(p).unwrap_or(value)
    };
    let (xi, yi) = (x as i64, y as i64);
    let spacing = settings.pixel_footprint(t).max(1e-30);
    [
        (at(xi + 1, yi) - at(xi - 1, yi)) / (2.0 * spacing),
        (at(xi, yi - 1) - at(xi, yi + 1)) / (2.0 * spacing),
        (value - prev) / step,
    ]
}

/// Renders with the reference method.
///
/// ```
/// use topocast::{ParticleSet, RenderSettings, TransferFunction};
/// let set = ParticleSet {
///     positions: vec![[0.0, 0.0, 0.0]],
///     support: vec![0.5],
///     fields: vec![("value".into(), vec![1.0])],
/// };
/// let tf = TransferFunction::preset("grey", [0.0, 1.0])?;
/// let settings = RenderSettings::for_particles(&set, set.three_quarter_view(), tf, 16, 12);
/// let (image, _) = topocast::render::reference::render(&set, &[1.0], &settings)?;
/// assert!(image.pixels.iter().any(|p| p[3] > 0.0), "the particle covers some pixels");
/// # Ok::<(), topocast::Error>(())
/// ```
pub fn render(
    particles: &ParticleSet,
    field: &[f32],
    settings: &RenderSettings,
) -> Result<(Image, RenderReport)> {
    settings.validate(particles)?;
    let start = std::time::Instant::now();
    let f = ReferenceField::new(particles, field, settings.kernel, settings.interpolant);
    let build_ms = start.elapsed().as_secs_f64() * 1e3;
    let basis = settings.camera.basis()?;
    let table = settings.transfer.table();
    let [lo, hi] = settings.transfer.domain;
    let shading = Shading {
        table: &table,
        domain_lo: lo as f64,
        inv_range: 1.0 / (hi as f64 - lo as f64),
        opacity_exponent: settings.step as f64 / settings.reference_step as f64,
        edge_weight: settings.edge_weight as f64,
        ert_alpha: settings.ert_alpha as f64,
    };
    let (w, h) = (settings.width, settings.height);
    let step = settings.step as f64;
    let iso = settings.iso_value as f64;
    let cut_rays = std::sync::atomic::AtomicU64::new(0);
    let cast_start = std::time::Instant::now();
    let pixels: Vec<[f32; 4]> = (0..h)
        .into_par_iter()
        .flat_map_iter(|y| {
            let (f, shading, cut_rays) = (&f, &shading, &cut_rays);
            (0..w).map(move |x| {
                let mut acc = [0.0f64; 4];
                let dir = basis.ray(x, y, w, h);
                let origin = basis.origin(x, y, w, h);
                if let Some((blo, bhi)) = f.bounds {
                    if let Some((enter, exit)) = ray_box(origin, dir, blo, bhi) {
                        let (k0, k1, cut) = sample_range(enter, exit, step, settings.max_steps);
                        if cut {
                            cut_rays.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        }
                        let mut prev: Option<f64> = None;
                        for k in k0..=k1 {
                            let p = origin + (k as f64 * step) * dir;
                            let sum = f.sum(p);
                            let value = sum.value(f.interpolant);
                            if !settings.mode.is_volume() {
                                if let (Some(v), Some(pv)) = (value, prev) {
                                    if crosses(pv, v, iso) {
                                        let g = gradient(f, &basis, settings, x, y, k, v, pv);
                                        let opacity = if settings.mode == RenderMode::Iso {
                                            1.0
                                        } else {
                                            settings.iso_opacity as f64
                                        };
                                        shading.composite_surface(
                                            iso,
                                            view_alignment(g),
                                            opacity,
                                            &mut acc,
                                        );
                                    }
                                }
                                prev = value;
                            }
                            if let Some(v) = value {
                                match settings.mode {
                                    RenderMode::Iso => {}
                                    RenderMode::Mip => Shading::keep_maximum(v, &mut acc),
                                    _ => shading.composite(v, sum.denominator, &mut acc),
                                }
                            }
                            if ray_opaque(&acc) {
                                break;
                            }
                        }
                    }
                }
                let acc = acc.map(|c| c as f32);
                if settings.mode == RenderMode::Mip {
                    shading.mip_colour(acc)
                } else {
                    acc
                }
            })
        })
        .collect();
    let cast_ms = cast_start.elapsed().as_secs_f64() * 1e3;
    let mut report = RenderReport {
        timings_ms: vec![("build".into(), build_ms), ("cast".into(), cast_ms)],
        ..Default::default()
    };
    let cut = cut_rays.into_inner();
    if cut > 0 {
        report
            .fallbacks
            .push(format!("{cut} rays cut at {} samples", settings.max_steps));
    }
    Ok((
        Image {
            width: w,
            height: h,
            pixels,
        },
        report,
    ))
}
