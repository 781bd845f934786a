//! The stability suite: every method (`reference`, `basic`, `tc` and `tc`
//! with each mechanism switched off) driven into each regime where one of its
//! assumptions breaks (supports larger than a leaf, a dense leaf, degenerate
//! bounds, sub-pixel particles, ...), each image compared with the f64
//! reference of the same view. `topocast stability` prints and writes the
//! table of STABILITY.md; `tests/stability.rs` runs the CI scale and fails on
//! any cell that is wrong without saying so.
//!
//! The rule a cell is judged by ([`Outcome`]): an image is exact when its
//! RMSE against the reference is at most [`EXACT_RMSE_BOUND`] (f32 on the GPU
//! against f64); otherwise it must carry an approximation the renderer
//! reported under `fallbacks` (LOD, a coarser level). A non-finite pixel, or
//! an inexact image without such a report, fails. An error is a result too,
//! when it says what to do.

use crate::data::camera::Camera;
use crate::data::field::Interpolant;
use crate::data::particles::ParticleSet;
use crate::data::transfer::TransferFunction;
use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::render::basic::BasicRenderer;
use crate::render::metrics::{self, ImageError};
use crate::render::tc::{TcRenderer, TcSwitches};
use crate::render::{reference, Edge, Image, RenderReport, RenderSettings};
use rand::{Rng, SeedableRng};

/// RMSE (linear premultiplied RGBA, 0..1) within which a GPU image counts as
/// the reference's: f32 arithmetic and sample order cost about 1e-6 here.
pub const EXACT_RMSE_BOUND: f64 = 1e-4;

/// How large the suite's sets are: `Ci` keeps the test command quick on
/// lavapipe, `Full` is what STABILITY.md reports (10^5 in one leaf, 10^7
/// particles).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Scale {
    Ci,
    Full,
}

/// One regime: a particle set and a view that break one assumption.
pub struct Regime {
    pub name: &'static str,
    /// What it breaks, in a few words.
    pub breaks: &'static str,
    pub set: ParticleSet,
    pub field: String,
    pub settings: RenderSettings,
    /// Facts about the set measured while building it (sub-pixel particles, ...).
    pub notes: Vec<String>,
}

/// A method as the table names it.
#[derive(Clone, Debug)]
pub struct Variant {
    pub label: String,
    pub kind: VariantKind,
}

#[derive(Clone, Debug)]
pub enum VariantKind {
    Reference,
    Basic,
    Tc(TcSwitches),
}

/// Every method: reference, basic, tc, and tc with each mechanism off.
pub fn variants() -> Vec<Variant> {
    variants_at(crate::render::tc::DEFAULT_TOLERANCE)
}

/// [`variants`], tc's at error tolerance `tolerance`.
pub fn variants_at(tolerance: f32) -> Vec<Variant> {
    let mut out = vec![
        Variant {
            label: "reference".into(),
            kind: VariantKind::Reference,
        },
        Variant {
            label: "basic".into(),
            kind: VariantKind::Basic,
        },
    ];
    for s in TcSwitches::table1() {
        let s = TcSwitches { tolerance, ..s };
        out.push(Variant {
            label: s.label(),
            kind: VariantKind::Tc(s),
        });
    }
    out
}

/// How a cell ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Outcome {
    /// Within [`EXACT_RMSE_BOUND`] of the reference, no fallback needed.
    BoundHeld,
    /// A fallback was taken and reported: exact (more passes, a slower
    /// path), or an approximation (LOD) whose error the table gives.
    FallbackTaken,
    /// The renderer refused with an error that says what to do.
    ErrorRaised,
    /// A loop hit its bound (lavapipe's 65535 iterations within one slab)
    /// and the renderer said so under `fallbacks`; the pixels it names are off.
    CutReported,
    /// Wrong without saying so, or non-finite pixels: a defect.
    Failed,
}

impl Outcome {
    pub fn word(self) -> &'static str {
        match self {
            Outcome::BoundHeld => "bound held",
            Outcome::FallbackTaken => "fallback taken",
            Outcome::ErrorRaised => "error raised",
            Outcome::CutReported => "loop bound hit, reported",
            Outcome::Failed => "FAILED",
        }
    }
}

/// One (regime, method) cell of the table.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Cell {
    pub regime: String,
    pub method: String,
    pub outcome: Outcome,
    pub error: Option<ImageError>,
    /// GPU milliseconds (build + cast, timestamps; median of the runs) or the
    /// reference's wall time.
    pub ms: Option<f64>,
    pub memory_bytes: u64,
    pub fallbacks: Vec<String>,
    /// The error's message when the renderer refused.
    pub message: Option<String>,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct RegimeReport {
    pub name: String,
    pub breaks: String,
    pub particles: usize,
    pub width: u32,
    pub height: u32,
    pub notes: Vec<String>,
    pub cells: Vec<Cell>,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    pub device: String,
    pub driver: String,
    pub commit: String,
    pub scale: Scale,
    pub runs: usize,
    pub exact_rmse_bound: f64,
    pub regimes: Vec<RegimeReport>,
}

impl Report {
    /// Every cell that is wrong without saying so.
    pub fn failures(&self) -> Vec<&Cell> {
        self.regimes
            .iter()
            .flat_map(|r| &r.cells)
            .filter(|c| c.outcome == Outcome::Failed)
            .collect()
    }

    pub fn cell(&self, regime: &str, method: &str) -> Option<&Cell> {
        self.regimes
            .iter()
            .find(|r| r.name == regime)?
            .cells
            .iter()
            .find(|c| c.method == method)
    }

    /// The Markdown table of STABILITY.md: one row per regime and method.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "Device: {} ({}), commit {}, scale {:?}, {} render(s) per GPU cell: one warm-up, then the (lower) median of the rest (sets over 2 million particles: one after the warm-up; the reference: one, wall clock); exact bound RMSE <= {:.0e}.\n\n",
            self.device, self.driver, self.commit, self.scale, self.runs, self.exact_rmse_bound
        );
        s.push_str("| regime | particles | method | behaviour | RMSE | max abs | px > 3 % (covered) | ms (GPU build + cast; reference: wall) | memory MiB | fallbacks / error |\n");
        s.push_str("|---|---:|---|---|---:|---:|---:|---:|---:|---|\n");
        for r in &self.regimes {
            for c in &r.cells {
                let (rmse, max_abs, over) = match &c.error {
                    Some(e) => (
                        format!("{:.1e}", e.rmse),
                        format!("{:.1e}", e.max_abs),
                        format!("{:.2} %", 100.0 * e.frac_covered_pixels_over_3pct),
                    ),
                    None => ("-".into(), "-".into(), "-".into()),
                };
                let ms =
                    c.ms.map(|m| format!("{m:.1}"))
                        .unwrap_or_else(|| "-".into());
                let mib = if c.memory_bytes > 0 {
                    format!("{:.1}", c.memory_bytes as f64 / (1024.0 * 1024.0))
                } else {
                    "-".into()
                };
                let said = match &c.message {
                    Some(m) => m.clone(),
                    None => c.fallbacks.join("; "),
                };
                s.push_str(&format!(
                    "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                    r.name,
                    r.particles,
                    c.method,
                    c.outcome.word(),
                    rmse,
                    max_abs,
                    over,
                    ms,
                    mib,
                    said.replace('|', "/")
                ));
            }
        }
        s.push_str("\nNotes measured with the sets:\n\n");
        for r in &self.regimes {
            s.push_str(&format!(
                "- **{}** ({}x{}): {}.",
                r.name, r.width, r.height, r.breaks
            ));
            for n in &r.notes {
                s.push_str(&format!(" {n}."));
            }
            s.push('\n');
        }
        s
    }
}

/// Judges one rendered image against the reference.
pub fn judge(image: &Image, truth: &Image, fallbacks: &[String]) -> Result<(Outcome, ImageError)> {
    let e = metrics::compare(image, truth)?;
    if image.has_non_finite() || !e.rmse.is_finite() {
        return Ok((Outcome::Failed, e));
    }
    let approximate = fallbacks.iter().any(|f| f.contains("approximation"));
    let cut = fallbacks.iter().any(|f| f.contains("may be wrong"));
    // A reported cut is named even where the image came out right. An
    // approximation (LOD) is judged by its report alone: the table gives its
    // error, and the --no-lod column checks the exact paths beneath it.
    let outcome = if cut {
        Outcome::CutReported
    } else if e.rmse <= EXACT_RMSE_BOUND {
        if fallbacks.is_empty() {
            Outcome::BoundHeld
        } else {
            Outcome::FallbackTaken
        }
    } else if approximate {
        Outcome::FallbackTaken
    } else {
        Outcome::Failed
    };
    Ok((outcome, e))
}

/// The default transfer function of a set: coolwarm over its field's range.
fn default_view(set: &ParticleSet, field: &str, width: u32, height: u32) -> Result<RenderSettings> {
    let values = set.field(field).unwrap_or(&[]);
    let domain = ParticleSet::field_range(values);
    let camera = set.three_quarter_view();
    Ok(RenderSettings::for_particles(
        set,
        camera,
        TransferFunction::preset("coolwarm", domain)?,
        width,
        height,
    )
    .with_edge(Edge::Soft, set))
}

fn with_value(mut set: ParticleSet, f: impl Fn([f32; 3]) -> f32) -> ParticleSet {
    let v = set.positions.iter().map(|p| f(*p)).collect();
    set.fields.push(("value".into(), v));
    set
}

fn smooth(p: [f32; 3]) -> f32 {
    (3.0 * p[0]).sin() + p[1] * p[2]
}

fn lattice(n: usize, lo: f32, hi: f32, h: f32) -> ParticleSet {
    let mut set = ParticleSet::default();
    let step = if n > 1 {
        (hi - lo) / (n - 1) as f32
    } else {
        0.0
    };
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                set.positions.push([
                    lo + i as f32 * step,
                    lo + j as f32 * step,
                    lo + k as f32 * step,
                ]);
                set.support.push(h);
            }
        }
    }
    set
}

/// Particles whose support radius is below the pixel footprint at their depth.
fn sub_pixel_particles(set: &ParticleSet, settings: &RenderSettings) -> Result<usize> {
    let b = settings.camera.basis()?;
    let mut n = 0;
    for (p, h) in set.positions.iter().zip(&set.support) {
        let d = glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) - b.eye;
        let depth = d.dot(b.forward);
        if depth > 0.0 && (*h as f64) < settings.pixel_footprint(depth) {
            n += 1;
        }
    }
    Ok(n)
}

/// Particles that no pixel ray passes within their support (checked against
/// the ray of the pixel nearest to the particle's projection).
pub fn missed_by_every_ray(set: &ParticleSet, settings: &RenderSettings) -> Result<usize> {
    let b = settings.camera.basis()?;
    let (w, h) = (settings.width, settings.height);
    let mut missed = 0;
    for (p, r) in set.positions.iter().zip(&set.support) {
        let x = glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let Some((px, depth)) = b.project(x, w, h) else {
            continue;
        };
        let (px, py) = (px[0].round(), px[1].round());
        if depth <= 0.0 || px < 0.0 || py < 0.0 || px >= w as f64 || py >= h as f64 {
            continue; // behind the eye or off screen
        }
        let ray = b.ray(px as u32, py as u32, w, h);
        let d = x - b.origin(px as u32, py as u32, w, h);
        let off = (d - d.dot(ray) * ray).length();
        if off >= *r as f64 {
            missed += 1;
        }
    }
    Ok(missed)
}

/// The regimes at `scale`, in the order of the table.
pub fn regimes(scale: Scale) -> Result<Vec<Regime>> {
    let full = scale == Scale::Full;
    let (w, h) = if full { (128, 96) } else { (64, 48) };
    let mut out = Vec::new();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(8);

    // Supports much larger than the leaf edge: every particle overlaps many nodes.
    {
        let n = if full { 20_000 } else { 3_000 };
        let set = crate::sim::scenes::random_set(n, 0.5, 0.5, 81);
        let settings = default_view(&set, "value", w, h)?;
        out.push(Regime {
            name: "large-supports",
            breaks: "supports (h = 0.5 of the unit cube) far larger than a leaf: every particle in many influence lists",
            set,
            field: "value".into(),
            settings,
            notes: vec![],
        });
    }
    // Support radii from 1e-6 to 1 of the extent in one set.
    {
        let n = if full { 20_000 } else { 3_000 };
        let set = crate::sim::scenes::random_set(n, 1e-6, 1.0, 82);
        let settings = default_view(&set, "value", w, h)?;
        let tiny = set.support.iter().filter(|h| **h < settings.step).count();
        out.push(Regime {
            name: "radii-1e-6-to-1",
            breaks: "support radii log-uniform from 1e-6 to 1 of the extent (the leaf size follows the smallest)",
            notes: vec![format!(
                "{tiny} of {n} supports are below the sample step {:.2e}, so samples can pass them (in the reference too)",
                settings.step
            )],
            set,
            field: "value".into(),
            settings,
        });
    }
    // A dense cluster inside one leaf, over a background lattice that sets the leaf size.
    {
        let k = if full { 100_000 } else { 10_000 };
        let mut set = lattice(10, 0.0, 1.0, 0.12);
        for _ in 0..k {
            let p = [
                0.5 + 1e-3 * rng.gen::<f32>(),
                0.5 + 1e-3 * rng.gen::<f32>(),
                0.5 + 1e-3 * rng.gen::<f32>(),
            ];
            set.positions.push(p);
            set.support.push(0.05);
        }
        let set = with_value(set, |p| smooth(p) + 2.0 * ((p[0] - 0.5) * 4000.0).sin());
        let settings = default_view(&set, "value", w, h)?;
        out.push(Regime {
            name: "dense-leaf",
            breaks: "10^5 (CI: 10^4) particles inside a 1e-3 cube, one leaf: influence lists and node cache far over their usual size",
            notes: vec![format!("{k} particles in the cluster, 1000 in the lattice")],
            set,
            field: "value".into(),
            settings,
        });
    }
    // Camera inside the cloud.
    {
        let n = if full { 20_000 } else { 4_000 };
        let hh = 2.0 * (1.0 / n as f32).cbrt();
        let set = crate::sim::scenes::random_set(n, hh, hh, 84);
        let mut settings = default_view(&set, "value", w, h)?;
        settings.camera = Camera {
            position: [0.5, 0.45, 0.4],
            target: [1.0, 0.6, 0.7],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 60.0,
            ortho: false,
        };
        out.push(Regime {
            name: "camera-inside",
            breaks:
                "the eye inside the cloud: rays start inside supports, no entry into the bounds",
            set,
            field: "value".into(),
            settings,
            notes: vec![],
        });
    }
    // Camera far away: LOD at its coarsest, supports below a pixel.
    {
        let scene = crate::sim::scenes::dam_at(20110601, if full { 1.0 } else { 2.5 });
        let set = scene.particles;
        let mut settings =
            RenderSettings::for_particles(&set, scene.camera, scene.transfer.clone(), w, h)
                .with_edge(Edge::Soft, &set);
        settings.camera = scene.camera.moved_away(16.0)?;
        let sub = sub_pixel_particles(&set, &settings)?;
        let n = set.len();
        out.push(Regime {
            name: "camera-far",
            breaks: "the dam from 16x its distance: particles smaller than a pixel, LOD at its coarsest",
            notes: vec![format!(
                "{sub} of {n} supports are smaller than the pixel footprint at their depth; the fluid is dense and its supports overlap, and {} particles are missed by every ray",
                missed_by_every_ray(&set, &settings)?
            )],
            set,
            field: scene.field.clone(),
            settings,
        });
    }
    // Sparse sub-pixel particles (spray seen from afar), without and with the
    // sub-pixel rule.
    {
        let n = if full { 20_000 } else { 3_000 };
        let set = crate::sim::scenes::random_set(n, 0.004, 0.004, 86);
        let mut settings = default_view(&set, "value", w, h)?;
        settings.camera = settings.camera.moved_away(4.0)?;
        let missed = missed_by_every_ray(&set, &settings)?;
        let clamped = set.with_min_support_pixels(&settings.camera, settings.height, 1.0)?;
        let missed_after = missed_by_every_ray(&clamped, &settings)?;
        out.push(Regime {
            name: "sub-pixel-sparse",
            breaks: "isolated particles of h = 0.004 seen from 4x the distance: supports far below a pixel",
            notes: vec![format!(
                "{missed} of {n} particles are missed by every ray (no ray passes within their support): they are not in the image of any method"
            )],
            set,
            field: "value".into(),
            settings: settings.clone(),
        });
        out.push(Regime {
            name: "sub-pixel-min-1px",
            breaks: "the same with --min-support-pixels 1: every support at least one pixel footprint (SPLASH's h >= half a pixel on its smoothing length)",
            notes: vec![format!("{missed_after} of {n} particles missed by every ray after the rule")],
            set: clamped,
            field: "value".into(),
            settings,
        });
    }
    // Rays grazing node and slab borders: particles, rays and samples exactly on them.
    {
        // Positions k/16 in [0, 1], h = 1/16: bounds [-1/16, 17/16], a root
        // cube of edge 2 at -1/16, leaves of 1/4: node borders at 3/16 + k/4.
        let set = with_value(lattice(17, 0.0, 1.0, 0.0625), smooth);
        let mut settings = default_view(&set, "value", 63, 47)?;
        // An odd image: the middle pixel's ray is the view axis, x = y = 7/16,
        // a border of every level; the step 1/64 puts samples on z borders.
        settings.camera = Camera {
            position: [0.4375, 0.4375, 4.0],
            target: [0.4375, 0.4375, 0.0],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 30.0,
            ortho: false,
        };
        settings.step = 1.0 / 64.0;
        settings.reference_step = settings.step;
        out.push(Regime {
            name: "grazing-borders",
            breaks: "axis-aligned rays along node and slab borders, particles and samples exactly on them",
            set,
            field: "value".into(),
            settings,
            notes: vec![],
        });
    }
    // Degenerate bounds: a plane and a line.
    {
        let mut set = ParticleSet::default();
        for j in 0..30 {
            for i in 0..30 {
                set.positions.push([i as f32 / 29.0, j as f32 / 29.0, 0.0]);
                set.support.push(0.08);
            }
        }
        let set = with_value(set, |p| p[0] + p[1]);
        let settings = default_view(&set, "value", w, h)?;
        out.push(Regime {
            name: "plane",
            breaks: "every particle in the plane z = 0: the bounds are flat but for the supports",
            set,
            field: "value".into(),
            settings,
            notes: vec![],
        });
        let mut set = ParticleSet::default();
        for i in 0..200 {
            set.positions.push([i as f32 / 199.0, 0.0, 0.0]);
            set.support.push(0.05);
        }
        let set = with_value(set, |p| p[0]);
        let settings = default_view(&set, "value", w, h)?;
        out.push(Regime {
            name: "line",
            breaks: "every particle on the x axis",
            set,
            field: "value".into(),
            settings,
            notes: vec![],
        });
    }
    // Coincident particles, one particle, none.
    {
        let mut set = ParticleSet::default();
        let mut values = Vec::new();
        for i in 0..1000 {
            set.positions.push([0.5, 0.5, 0.5]);
            set.support.push(0.1);
            values.push(i as f32 / 999.0);
        }
        for _ in 0..100 {
            set.positions.push([rng.gen(), rng.gen(), rng.gen()]);
            set.support.push(0.1);
            values.push(0.5);
        }
        set.fields.push(("value".into(), values));
        let settings = default_view(&set, "value", w, h)?;
        out.push(Regime {
            name: "coincident",
            breaks: "1000 particles at one point (values 0..1) among 100 others",
            set,
            field: "value".into(),
            settings,
            notes: vec![],
        });
        let mut set = ParticleSet::default();
        set.positions.push([0.5, 0.5, 0.5]);
        set.support.push(0.2);
        set.fields.push(("value".into(), vec![1.0]));
        let settings = default_view(&set, "value", w, h)?;
        out.push(Regime {
            name: "one-particle",
            breaks: "a single particle",
            set,
            field: "value".into(),
            settings,
            notes: vec![],
        });
        let mut set = ParticleSet::default();
        set.fields.push(("value".into(), vec![]));
        let mut settings = default_view(&set, "value", w, h)?;
        settings.camera = Camera {
            position: [2.0, 1.5, 2.0],
            target: [0.0, 0.0, 0.0],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 40.0,
            ortho: false,
        };
        settings.step = 0.01;
        settings.reference_step = 0.01;
        out.push(Regime {
            name: "empty",
            breaks: "no particle at all",
            set,
            field: "value".into(),
            settings,
            notes: vec![],
        });
    }
    // Particles exactly on the bounds: supports ending on the root cube's faces.
    {
        // Positions in [1/4, 3/4] with h = 1/4: the bounds are exactly [0, 1]^3
        // (a power-of-two root cube), corner particles touch every face.
        let set = with_value(lattice(9, 0.25, 0.75, 0.25), smooth);
        let settings = default_view(&set, "value", w, h)?;
        out.push(Regime {
            name: "on-bounds",
            breaks: "supports ending exactly on the faces of a power-of-two root cube, particles on the corners",
            set,
            field: "value".into(),
            settings,
            notes: vec![],
        });
    }
    // Free surfaces: a constant field in a box, Shepard with a hard edge, the
    // soft edge (default) and the SPH interpolant (the alternative).
    {
        let spacing = 1.0 / 11.0;
        let hh = 2.2 * spacing;
        let mut set = lattice(12, 0.0, 1.0, hh);
        let n = set.len();
        set.fields.push(("value".into(), vec![1.0; n]));
        let rho = 1000.0f32;
        set.fields
            .push(("mass".into(), vec![rho * spacing * spacing * spacing; n]));
        set.fields.push(("density".into(), vec![rho; n]));
        let profile = free_surface_profile(&set, hh as f64);
        let base = default_view(&set, "value", w, h)?;
        let mut settings = base.clone();
        settings.transfer = TransferFunction::preset("coolwarm", [0.0, 1.0])?;
        let mut hard = settings.clone();
        hard.edge_weight = 0.0;
        let mut sph = settings.clone();
        sph.interpolant = Interpolant::Sph;
        out.push(Regime {
            name: "free-surface-shepard-hard",
            breaks: "a constant field in a box, plain eq. (1): Shepard normalisation keeps the full value out to the last support (the edge artefact)",
            notes: vec![profile.clone()],
            set: set.clone(),
            field: "value".into(),
            settings: hard,
        });
        out.push(Regime {
            name: "free-surface-shepard-soft",
            breaks: "the same box with the default soft edge: opacity fades with the weight sum",
            set: set.clone(),
            field: "value".into(),
            settings,
            notes: vec![],
        });
        out.push(Regime {
            name: "free-surface-sph",
            breaks: "the same box with the SPH interpolant (--interpolant sph), the alternative: the value itself falls off at the surface",
            set,
            field: "value".into(),
            settings: sph,
            notes: vec![],
        });
    }
    // Samples whose weight sum is zero or underflows.
    {
        let mut set = ParticleSet::default();
        let mut values = Vec::new();
        // Particles so small (h = 1e-7) that no sample lands in their support,
        // and tiny weights near the edges of a few normal ones (hard edge).
        for _ in 0..2000 {
            set.positions.push([rng.gen(), rng.gen(), rng.gen()]);
            set.support.push(1e-7);
            values.push(rng.gen::<f32>());
        }
        for i in 0..27 {
            set.positions.push([
                0.25 + 0.25 * (i % 3) as f32,
                0.25 + 0.25 * ((i / 3) % 3) as f32,
                0.25 + 0.25 * (i / 9) as f32,
            ]);
            set.support.push(0.1);
            values.push(1e30);
        }
        set.fields.push(("value".into(), values));
        let mut settings = default_view(&set, "value", w, h)?;
        settings.transfer = TransferFunction::preset("coolwarm", [0.0, 1e30])?;
        settings.step = 0.01;
        settings.reference_step = 0.01;
        settings.edge_weight = 0.0;
        out.push(Regime {
            name: "zero-weights",
            breaks: "2000 supports of 1e-7 that no sample meets (weight sum 0), 27 of 0.1 with values 1e30, hard edge: sums near the support edge underflow in f32",
            set,
            field: "value".into(),
            settings,
            notes: vec![],
        });
    }
    // The largest sets: 10^7 and 8 x 10^6, the most whose positions fit one
    // storage buffer on lavapipe (128 MiB binds); CI: 2 x 10^5.
    let sizes: &[(usize, &'static str)] = if full {
        &[(10_000_000, "random-1e7"), (8_000_000, "random-8e6")]
    } else {
        &[(200_000, "random-2e5")]
    };
    for (n, name) in sizes {
        let hh = 2.0 * (1.0 / *n as f32).cbrt();
        let set = crate::sim::scenes::random_set(*n, hh, hh, 87);
        let settings = default_view(&set, "value", w, h)?;
        out.push(Regime {
            name,
            breaks: "a large random set, about 30 neighbours per particle: where the buffers reach the device's limits",
            set,
            field: "value".into(),
            settings,
            notes: vec![],
        });
    }
    Ok(out)
}

/// The reference field along the x axis through a free surface: the Shepard
/// and SPH values at distances from the last particle layer (x = 1).
fn free_surface_profile(set: &ParticleSet, h: f64) -> String {
    let values = set.field("value").unwrap_or(&[]);
    let shepard =
        reference::ReferenceField::new(set, values, crate::Kernel::default(), Interpolant::Shepard);
    let sph =
        reference::ReferenceField::new(set, values, crate::Kernel::default(), Interpolant::Sph);
    let mut parts = Vec::new();
    for d in [-0.5, 0.0, 0.25, 0.5, 0.75, 0.95] {
        let x = glam::DVec3::new(1.0 + d * h, 0.5, 0.5);
        let f = |v: Option<f64>| {
            v.map(|v| format!("{v:.3}"))
                .unwrap_or_else(|| "empty".into())
        };
        parts.push(format!(
            "{:+.2}h: {} / {}",
            d,
            f(shepard.value(x)),
            f(sph.value(x))
        ));
    }
    format!(
        "constant field 1, value (Shepard / SPH) at a distance from the outer layer: {}",
        parts.join(", ")
    )
}

/// Renders `regime` with `variant` `runs` times after one warm-up.
fn render_variant(
    ctx: &Context,
    basic: &BasicRenderer,
    tc: &TcRenderer,
    variant: &Variant,
    regime: &Regime,
    runs: usize,
) -> Result<(Image, RenderReport, Option<f64>)> {
    let values = regime
        .set
        .field(&regime.field)
        .ok_or_else(|| Error::Invalid(format!("no field {}", regime.field)))?;
    let once = || -> Result<(Image, RenderReport)> {
        match &variant.kind {
            VariantKind::Reference => reference::render(&regime.set, values, &regime.settings),
            VariantKind::Basic => basic.render(ctx, &regime.set, values, &regime.settings),
            VariantKind::Tc(s) => tc.render(ctx, &regime.set, values, &regime.settings, s),
        }
    };
    let mut times = Vec::new();
    let mut last = once()?;
    for _ in 0..runs.saturating_sub(1) {
        let r = once()?;
        times.push(r.1.timings_ms.iter().map(|(_, ms)| ms).sum::<f64>());
        last = r;
    }
    if times.is_empty() {
        times.push(last.1.timings_ms.iter().map(|(_, ms)| ms).sum::<f64>());
    }
    times.sort_by(f64::total_cmp);
    let median = times[(times.len() - 1) / 2];
    Ok((last.0, last.1, Some(median)))
}

/// Runs the suite. `runs`: renders per cell (the first is the warm-up when
/// there are more). `progress` hears each cell as it ends.
pub fn run(
    ctx: &Context,
    scale: Scale,
    runs: usize,
    progress: impl FnMut(&str, &Cell),
) -> Result<Report> {
    run_only(ctx, scale, runs, &[], progress)
}

/// As [`run`], for the regimes named in `only` (all when empty).
pub fn run_only(
    ctx: &Context,
    scale: Scale,
    runs: usize,
    only: &[String],
    progress: impl FnMut(&str, &Cell),
) -> Result<Report> {
    run_at(
        ctx,
        scale,
        runs,
        only,
        crate::render::tc::DEFAULT_TOLERANCE,
        progress,
    )
}

/// As [`run_only`], tc at error tolerance `tolerance`.
pub fn run_at(
    ctx: &Context,
    scale: Scale,
    runs: usize,
    only: &[String],
    tolerance: f32,
    mut progress: impl FnMut(&str, &Cell),
) -> Result<Report> {
    let basic = BasicRenderer::new(ctx)?;
    let tc = TcRenderer::new(ctx)?;
    let mut regimes_out = Vec::new();
    let all = regimes(scale)?;
    if let Some(unknown) = only
        .iter()
        .find(|n| !all.iter().any(|r| r.name == n.as_str()))
    {
        return Err(Error::Invalid(format!(
            "no regime named {unknown}; the regimes: {}",
            all.iter().map(|r| r.name).collect::<Vec<_>>().join(", ")
        )));
    }
    for regime in all {
        if !only.is_empty() && !only.iter().any(|n| n == regime.name) {
            continue;
        }
        let values = regime.set.field(&regime.field).unwrap_or(&[]);
        let (truth, _) = reference::render(&regime.set, values, &regime.settings)?;
        let mut cells = Vec::new();
        for variant in variants_at(tolerance) {
            // The reference is timed once; the largest set gets one timed run
            // after its warm-up (each of its renders takes seconds on lavapipe).
            let runs = if matches!(variant.kind, VariantKind::Reference) {
                1
            } else if regime.set.len() > 2_000_000 {
                runs.min(2)
            } else {
                runs
            };
            let cell = match render_variant(ctx, &basic, &tc, &variant, &regime, runs) {
                Ok((image, report, ms)) => {
                    let (outcome, error) = judge(&image, &truth, &report.fallbacks)?;
                    Cell {
                        regime: regime.name.into(),
                        method: variant.label.clone(),
                        outcome,
                        error: Some(error),
                        ms,
                        memory_bytes: report.memory_bytes,
                        fallbacks: report.fallbacks,
                        message: None,
                    }
                }
                Err(e) => Cell {
                    regime: regime.name.into(),
                    method: variant.label.clone(),
                    outcome: Outcome::ErrorRaised,
                    error: None,
                    ms: None,
                    memory_bytes: 0,
                    fallbacks: vec![],
                    message: Some(e.to_string()),
                },
            };
            progress(regime.name, &cell);
            cells.push(cell);
        }
        regimes_out.push(RegimeReport {
            name: regime.name.into(),
            breaks: regime.breaks.into(),
            particles: regime.set.len(),
            width: regime.settings.width,
            height: regime.settings.height,
            notes: regime.notes,
            cells,
        });
    }
    let info = ctx.info();
    Ok(Report {
        device: info.name.clone(),
        driver: info.driver_info.clone(),
        commit: env!("TOPOCAST_COMMIT").into(),
        scale,
        runs,
        exact_rmse_bound: EXACT_RMSE_BOUND,
        regimes: regimes_out,
    })
}
